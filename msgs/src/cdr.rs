//! Whole-message CDR encoding as ROS 2 puts it on the wire and in bags: a 4-byte encapsulation header
//! (`00 01 00 00`, CDR little endian) followed by the XCDR1 body.

use byteorder::LittleEndian;

/// The encapsulation header of little-endian plain CDR.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
const CDR_BE_HEADER: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    #[error("message too short for a CDR encapsulation header ({0} bytes)")]
    TooShort(usize),
    #[error("unsupported CDR encapsulation {0:02x?} (only plain CDR is used by ROS 2)")]
    Encapsulation([u8; 2]),
    #[error("CDR: {0}")]
    Codec(#[from] cdr_encoding::Error),
}

/// Serializes `value` with the encapsulation header, as `rclcpp` publishes it.
pub fn to_bytes<T: serde::Serialize>(value: &T) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&CDR_LE_HEADER);
    cdr_encoding::to_writer::<T, LittleEndian, _>(&mut out, value)?;
    Ok(out)
}

/// Deserializes a message that starts with the encapsulation header (either byte order).
pub fn from_bytes<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, CdrError> {
    if bytes.len() < 4 {
        return Err(CdrError::TooShort(bytes.len()));
    }
    let header = [bytes[0], bytes[1], bytes[2], bytes[3]];
    let body = &bytes[4..];
    if header[..2] == CDR_LE_HEADER[..2] {
        Ok(cdr_encoding::from_bytes::<T, LittleEndian>(body)?.0)
    } else if header[..2] == CDR_BE_HEADER[..2] {
        Ok(cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body)?.0)
    } else {
        Err(CdrError::Encapsulation([header[0], header[1]]))
    }
}
