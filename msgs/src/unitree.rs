//! What the G1 needs beyond the field layout: Unitree's CRC and the wireless remote bytes.
//!
//! The robot (and Unitree's SDKs) check a CRC over the *packed C layout* of the message, not over its
//! CDR form: the C structs have natural alignment with zero padding (two bytes after `mode_machine`,
//! three after each motor's `mode`, two after the IMU temperature). The CRC is therefore computed here
//! from a freshly packed, zero-initialised buffer every time. Computing it over reused memory whose
//! padding holds stale bytes gives a CRC the robot rejects, and it drops the command without a word.

use crate::unitree_hg::msg::{IMUState, LowCmd, LowState, MotorCmd, MotorState};

/// Bytes of the packed `LowCmd_` C struct (the CRC covers all but the last four).
pub const LOWCMD_PACKED_LEN: usize = 1004;
/// Bytes of the packed `LowState_` C struct.
pub const LOWSTATE_PACKED_LEN: usize = 2092;
/// Number of motor slots in hg messages (29 body motors are used on the G1 29-DoF, the rest are spare).
pub const MOTOR_SLOTS: usize = 35;

/// CRC-32/MPEG-2 (polynomial 0x04C11DB7, init 0xFFFFFFFF, no reflection, no final xor) over the
/// packed struct read as little-endian 32-bit words, each word fed most significant byte first:
/// the algorithm of Unitree's `crc32_core`.
const UNITREE_CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_MPEG_2);

fn crc_of_packed(packed: &[u8]) -> u32 {
    debug_assert_eq!(packed.len() % 4, 0);
    let mut digest = UNITREE_CRC.digest();
    // Every word but the last, which is the CRC field itself.
    for word in packed[..packed.len() - 4].chunks_exact(4) {
        let w = u32::from_le_bytes([word[0], word[1], word[2], word[3]]);
        digest.update(&w.to_be_bytes());
    }
    digest.finalize()
}

/// Appends little-endian fields at their natural C alignment, padding with zeros.
struct Packer {
    buf: Vec<u8>,
}

impl Packer {
    fn with_capacity(n: usize) -> Self {
        Packer {
            buf: Vec::with_capacity(n),
        }
    }
    fn align(&mut self, a: usize) {
        while !self.buf.len().is_multiple_of(a) {
            self.buf.push(0);
        }
    }
    fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    fn i16(&mut self, v: i16) {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Ends a struct whose strictest member is 4-byte aligned (every struct here).
    fn end_struct(&mut self) {
        self.align(4);
    }
}

fn pack_motor_cmd(p: &mut Packer, m: &MotorCmd) {
    p.u8(m.mode);
    for v in [m.q, m.dq, m.tau, m.kp, m.kd] {
        p.f32(v);
    }
    p.u32(m.reserve);
    p.end_struct();
}

fn pack_imu(p: &mut Packer, imu: &IMUState) {
    for v in imu
        .quaternion
        .iter()
        .chain(&imu.gyroscope)
        .chain(&imu.accelerometer)
        .chain(&imu.rpy)
    {
        p.f32(*v);
    }
    p.i16(imu.temperature);
    p.end_struct();
}

fn pack_motor_state(p: &mut Packer, m: &MotorState) {
    p.u8(m.mode);
    for v in [m.q, m.dq, m.ddq, m.tau_est] {
        p.f32(v);
    }
    for t in m.temperature {
        p.i16(t);
    }
    p.f32(m.vol);
    for s in m.sensor {
        p.u32(s);
    }
    p.u32(m.motorstate);
    for r in m.reserve {
        p.u32(r);
    }
    p.end_struct();
}

impl LowCmd {
    /// The packed C layout the CRC is defined over (1004 bytes, zero padding).
    pub fn packed(&self) -> Vec<u8> {
        let mut p = Packer::with_capacity(LOWCMD_PACKED_LEN);
        p.u8(self.mode_pr);
        p.u8(self.mode_machine);
        p.align(4);
        for m in &self.motor_cmd {
            pack_motor_cmd(&mut p, m);
        }
        for r in self.reserve {
            p.u32(r);
        }
        p.u32(self.crc);
        debug_assert_eq!(p.buf.len(), LOWCMD_PACKED_LEN);
        p.buf
    }

    /// Unitree's CRC of this command (the `crc` field itself is not covered).
    pub fn compute_crc(&self) -> u32 {
        crc_of_packed(&self.packed())
    }

    /// Sets `crc` to the value the robot expects. Call it last, after every other field is final.
    pub fn seal(&mut self) {
        self.crc = self.compute_crc();
    }

    pub fn crc_is_valid(&self) -> bool {
        self.crc == self.compute_crc()
    }
}

impl LowState {
    /// The packed C layout the CRC is defined over (2092 bytes, zero padding).
    pub fn packed(&self) -> Vec<u8> {
        let mut p = Packer::with_capacity(LOWSTATE_PACKED_LEN);
        for v in self.version {
            p.u32(v);
        }
        p.u8(self.mode_pr);
        p.u8(self.mode_machine);
        p.u32(self.tick);
        pack_imu(&mut p, &self.imu_state);
        for m in &self.motor_state {
            pack_motor_state(&mut p, m);
        }
        for b in self.wireless_remote {
            p.u8(b);
        }
        for r in self.reserve {
            p.u32(r);
        }
        p.u32(self.crc);
        debug_assert_eq!(p.buf.len(), LOWSTATE_PACKED_LEN);
        p.buf
    }

    pub fn compute_crc(&self) -> u32 {
        crc_of_packed(&self.packed())
    }

    pub fn seal(&mut self) {
        self.crc = self.compute_crc();
    }

    pub fn crc_is_valid(&self) -> bool {
        self.crc == self.compute_crc()
    }

    /// The wireless remote as the robot reports it in `wireless_remote`.
    pub fn remote(&self) -> Remote {
        Remote::parse(&self.wireless_remote)
    }
}

/// Buttons and sticks of the G1's wireless remote.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Remote {
    /// Button bitfield; test bits with the `BUTTON_*` constants.
    pub buttons: u16,
    pub lx: f32,
    pub rx: f32,
    pub ry: f32,
    pub ly: f32,
}

impl Remote {
    pub const BUTTON_R1: u16 = 1 << 0;
    pub const BUTTON_L1: u16 = 1 << 1;
    pub const BUTTON_START: u16 = 1 << 2;
    pub const BUTTON_SELECT: u16 = 1 << 3;
    pub const BUTTON_R2: u16 = 1 << 4;
    pub const BUTTON_L2: u16 = 1 << 5;
    pub const BUTTON_F1: u16 = 1 << 6;
    pub const BUTTON_F2: u16 = 1 << 7;
    pub const BUTTON_A: u16 = 1 << 8;
    pub const BUTTON_B: u16 = 1 << 9;
    pub const BUTTON_X: u16 = 1 << 10;
    pub const BUTTON_Y: u16 = 1 << 11;
    pub const BUTTON_UP: u16 = 1 << 12;
    pub const BUTTON_RIGHT: u16 = 1 << 13;
    pub const BUTTON_DOWN: u16 = 1 << 14;
    pub const BUTTON_LEFT: u16 = 1 << 15;

    /// Layout: bytes 2..4 buttons (u16), 4..8 lx, 8..12 rx, 12..16 ry, 20..24 ly (f32, little endian).
    pub fn parse(raw: &[u8; 40]) -> Remote {
        let f = |i: usize| f32::from_le_bytes([raw[i], raw[i + 1], raw[i + 2], raw[i + 3]]);
        Remote {
            buttons: u16::from_le_bytes([raw[2], raw[3]]),
            lx: f(4),
            rx: f(8),
            ry: f(12),
            ly: f(20),
        }
    }

    pub fn pressed(&self, button: u16) -> bool {
        self.buttons & button != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unitree's `crc32_core`, written bit by bit from its description: for every 32-bit word, shift
    /// the word's bits in from the most significant end; polynomial 0x04C11DB7, start 0xFFFFFFFF.
    fn reference_crc(words: &[u32]) -> u32 {
        let mut crc: u32 = 0xFFFF_FFFF;
        for &w in words {
            let mut bit = 1u32 << 31;
            while bit != 0 {
                let top = crc & 0x8000_0000 != 0;
                crc <<= 1;
                if top {
                    crc ^= 0x04C1_1DB7;
                }
                if w & bit != 0 {
                    crc ^= 0x04C1_1DB7;
                }
                bit >>= 1;
            }
        }
        crc
    }

    fn words(packed: &[u8]) -> Vec<u32> {
        packed[..packed.len() - 4]
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }

    #[test]
    fn reference_matches_the_standard_check_value() {
        // CRC-32/MPEG-2 of the ASCII bytes "123456789" is 0x0376E6E7. Unitree's word-wise variant equals
        // it when the bytes are fed as big-endian words, which the first two words here are; one more
        // byte cannot be expressed as a word, so check 8 bytes against the byte-wise crate instead.
        let bytes = b"12345678";
        let ws: Vec<u32> = bytes
            .chunks_exact(4)
            .map(|c| u32::from_be_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        assert_eq!(reference_crc(&ws), UNITREE_CRC.checksum(bytes));
        assert_eq!(UNITREE_CRC.checksum(b"123456789"), 0x0376_E6E7);
    }

    #[test]
    fn lowcmd_crc_matches_reference_on_fixed_vectors() {
        let mut cmd = LowCmd::default();
        assert_eq!(cmd.packed().len(), LOWCMD_PACKED_LEN);
        assert_eq!(cmd.compute_crc(), reference_crc(&words(&cmd.packed())));
        cmd.mode_machine = 5;
        for (i, m) in cmd.motor_cmd.iter_mut().enumerate() {
            m.mode = 1;
            m.q = 0.1 * i as f32;
            m.kp = 40.0;
            m.kd = 2.0;
        }
        cmd.seal();
        assert!(cmd.crc_is_valid());
        assert_eq!(cmd.crc, reference_crc(&words(&cmd.packed())));
        // The padding is zero and sits where the C compiler puts it.
        let p = cmd.packed();
        assert_eq!(&p[2..4], &[0, 0]);
        assert_eq!(p[4], 1);
        assert_eq!(&p[5..8], &[0, 0, 0]);
        assert_eq!(f32::from_le_bytes([p[36], p[37], p[38], p[39]]), 0.1);
        cmd.motor_cmd[3].q += 1e-3;
        assert!(!cmd.crc_is_valid());
    }

    #[test]
    fn lowstate_crc_matches_reference() {
        let mut s = LowState {
            tick: 1234,
            ..LowState::default()
        };
        s.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
        s.imu_state.temperature = -3;
        s.motor_state[7].q = 0.5;
        s.motor_state[7].temperature = [40, 41];
        s.wireless_remote[3] = 0x01;
        s.seal();
        let p = s.packed();
        assert_eq!(p.len(), LOWSTATE_PACKED_LEN);
        assert_eq!(s.crc, reference_crc(&words(&p)));
        assert_eq!(u32::from_le_bytes([p[12], p[13], p[14], p[15]]), 1234);
        // IMU temperature at 68, then two bytes of padding before the first motor.
        assert_eq!(i16::from_le_bytes([p[68], p[69]]), -3);
        assert_eq!(&p[70..72], &[0, 0]);
        assert!(s.remote().pressed(Remote::BUTTON_A));
    }
}
