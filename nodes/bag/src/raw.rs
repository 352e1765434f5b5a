//! Serialized messages as opaque bytes on DDS: a RustDDS adapter that keeps what the wire carried, and
//! one that writes recorded bytes back unchanged. This is what lets the recorder and player handle any
//! topic, including types this build has never heard of.

use bytes::Bytes;
use rustdds::no_key::{Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter};
use rustdds::RepresentationIdentifier;

/// The CDR encapsulation header of little-endian plain CDR (XCDR1), which ROS 2 uses.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// The big-endian form.
pub const CDR_BE_HEADER: [u8; 4] = [0x00, 0x00, 0x00, 0x00];
pub const ENCAPSULATION_HEADER_LEN: usize = 4;

/// A serialized message as rosbag2 stores it: encapsulation header followed by the CDR body.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawMessage(pub Bytes);

#[derive(Debug, thiserror::Error)]
pub enum RawError {
    #[error("unsupported data representation {0:?} (only plain CDR is recorded)")]
    Representation(RepresentationIdentifier),
    #[error("message of {0} bytes is shorter than its CDR encapsulation header")]
    TooShort(usize),
    #[error("big-endian CDR cannot be replayed by this player")]
    BigEndian,
}

/// Receives samples as raw bytes, re-attaching the encapsulation header RustDDS strips.
pub struct RawAdapter;

#[derive(Clone, Copy)]
pub struct RawDecoder;

impl DeserializerAdapter<RawMessage> for RawAdapter {
    type Error = RawError;
    type Decoded = RawMessage;

    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &[
            RepresentationIdentifier::CDR_LE,
            RepresentationIdentifier::CDR_BE,
        ]
    }

    fn transform_decoded(decoded: RawMessage) -> RawMessage {
        decoded
    }
}

impl DefaultDecoder<RawMessage> for RawAdapter {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}

impl<'de> Decode<'de, RawMessage> for RawDecoder {
    type Error = RawError;

    fn decode_bytes(
        self,
        input: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> Result<RawMessage, RawError> {
        let header = if encoding == RepresentationIdentifier::CDR_LE {
            CDR_LE_HEADER
        } else if encoding == RepresentationIdentifier::CDR_BE {
            CDR_BE_HEADER
        } else {
            return Err(RawError::Representation(encoding));
        };
        // The encapsulation options (padding bits) are not passed on by RustDDS; they are zero here,
        // which every CDR reader accepts.
        let mut v = Vec::with_capacity(ENCAPSULATION_HEADER_LEN + input.len());
        v.extend_from_slice(&header);
        v.extend_from_slice(input);
        Ok(RawMessage(Bytes::from(v)))
    }
}

impl RawMessage {
    /// The recorded bytes, checked to be little-endian CDR as the serializer below announces.
    pub fn for_replay(data: &[u8]) -> Result<RawMessage, RawError> {
        if data.len() < ENCAPSULATION_HEADER_LEN {
            return Err(RawError::TooShort(data.len()));
        }
        if data[..2] != CDR_LE_HEADER[..2] {
            return Err(RawError::BigEndian);
        }
        Ok(RawMessage(Bytes::copy_from_slice(data)))
    }
}

/// Writes recorded bytes as they are (RustDDS adds the encapsulation header itself, so it is cut off here).
pub struct RawSerializer;

impl SerializerAdapter<RawMessage> for RawSerializer {
    type Error = RawError;

    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }

    fn to_bytes(value: &RawMessage) -> Result<Bytes, RawError> {
        if value.0.len() < ENCAPSULATION_HEADER_LEN {
            return Err(RawError::TooShort(value.0.len()));
        }
        Ok(value.0.slice(ENCAPSULATION_HEADER_LEN..))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_restored_and_stripped() {
        let m = RawDecoder
            .decode_bytes(&[1, 2, 3], RepresentationIdentifier::CDR_LE)
            .unwrap();
        assert_eq!(&m.0[..], &[0, 1, 0, 0, 1, 2, 3]);
        assert_eq!(&RawSerializer::to_bytes(&m).unwrap()[..], &[1, 2, 3]);
        assert!(RawMessage::for_replay(&[0, 0, 0, 0, 9]).is_err());
        assert!(RawDecoder
            .decode_bytes(&[1], RepresentationIdentifier::PL_CDR_LE)
            .is_err());
    }
}
