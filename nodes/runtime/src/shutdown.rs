//! SIGINT / SIGTERM handling: a flag, an async wait, and a second signal that exits at once.

use std::sync::{
    atomic::{AtomicBool, Ordering},
    Arc, OnceLock,
};

use event_listener::Event;
use signal_hook::consts::{SIGINT, SIGTERM};

/// Exit status after a second signal, as a shell reports death by SIGINT.
pub const FORCED_EXIT_CODE: i32 = 130;

/// Shared shutdown state. Cheap to clone.
#[derive(Clone, Default)]
pub struct Shutdown {
    inner: Arc<Inner>,
}

#[derive(Default)]
struct Inner {
    requested: AtomicBool,
    event: Event,
}

impl Shutdown {
    pub fn new() -> Self {
        Self::default()
    }

    /// Ask everything waiting on this to stop.
    pub fn request(&self) {
        self.inner.requested.store(true, Ordering::SeqCst);
        self.inner.event.notify(usize::MAX);
    }

    pub fn is_requested(&self) -> bool {
        self.inner.requested.load(Ordering::SeqCst)
    }

    /// Resolves once shutdown is requested.
    pub async fn wait(&self) {
        loop {
            if self.is_requested() {
                return;
            }
            let listener = self.inner.event.listen();
            if self.is_requested() {
                return;
            }
            listener.await;
        }
    }
}

static PROCESS_SHUTDOWN: OnceLock<Shutdown> = OnceLock::new();

/// The process's shutdown state, with SIGINT/SIGTERM handlers installed on first use: the first
/// signal requests shutdown, a second one exits immediately with [`FORCED_EXIT_CODE`].
pub fn process_shutdown() -> anyhow::Result<Shutdown> {
    if let Some(s) = PROCESS_SHUTDOWN.get() {
        return Ok(s.clone());
    }
    let shutdown = Shutdown::new();
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
        .map_err(|e| anyhow::anyhow!("cannot install SIGINT/SIGTERM handlers: {e}"))?;
    let for_thread = shutdown.clone();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            for signal in signals.forever() {
                if for_thread.is_requested() {
                    log::error!("second signal {signal}: exiting now");
                    std::process::exit(FORCED_EXIT_CODE);
                }
                log::info!("signal {signal} received: shutting down");
                for_thread.request();
            }
        })?;
    let _ = PROCESS_SHUTDOWN.set(shutdown);
    Ok(PROCESS_SHUTDOWN.get().expect("just set").clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wait_resolves_after_request_from_another_thread() {
        let s = Shutdown::new();
        assert!(!s.is_requested());
        let s2 = s.clone();
        let t = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(20));
            s2.request();
        });
        smol::block_on(s.wait());
        assert!(s.is_requested());
        t.join().unwrap();
        smol::block_on(s.wait()); // already requested: immediate
    }
}
