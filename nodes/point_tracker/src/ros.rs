//! Start-up check of the socket receive buffer (DESIGN.md: raw images need a large one).

/// Receive buffer size that raw 640×480 images need (DESIGN.md: below this most are lost).
pub const MIN_RMEM_MAX_BYTES: u64 = 4 * 1024 * 1024;

/// Warns when `net.core.rmem_max` is below [`MIN_RMEM_MAX_BYTES`], with the line that fixes it.
pub fn check_receive_buffer() {
    match std::fs::read_to_string("/proc/sys/net/core/rmem_max").ok().and_then(|s| s.trim().parse::<u64>().ok()) {
        Some(v) if v < MIN_RMEM_MAX_BYTES => log::warn!(
            "net.core.rmem_max is {v} bytes: raw images will mostly be lost; fix with `sudo sysctl -w net.core.rmem_max={MIN_RMEM_MAX_BYTES}`"
        ),
        Some(_) => {}
        None => log::warn!("cannot read net.core.rmem_max; raw images need at least {MIN_RMEM_MAX_BYTES} bytes"),
    }
}
