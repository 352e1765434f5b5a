//! Serde helpers the generated types use for the two shapes serde's derive cannot express as CDR wants.

/// `uint8[]` fields: one length-prefixed byte buffer in CDR (one `memcpy` instead of one call per
/// element, which matters for images), a plain list of integers in human-readable formats (YAML, JSON).
pub mod bytes {
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[u8], s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable() {
            s.collect_seq(v.iter())
        } else {
            s.serialize_bytes(v)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        // Mirror of `serialize`: serde_yaml has no byte strings at all, so text formats read a list of ints.
        if d.is_human_readable() {
            <Vec<u8> as serde::Deserialize>::deserialize(d)
        } else {
            serde_bytes::deserialize::<serde_bytes::ByteBuf, D>(d).map(|b| b.into_vec())
        }
    }
}

/// Fixed-size arrays `T[N]`: a tuple of N elements (no length on the wire), for any N (serde's derive
/// stops at 32; unitree_hg has `MotorCmd[35]`).
pub mod array {
    use serde::de::{Deserialize, Deserializer, Error, SeqAccess, Visitor};
    use serde::ser::{Serialize, SerializeTuple, Serializer};
    use std::marker::PhantomData;

    pub fn serialize<S: Serializer, T: Serialize, const N: usize>(
        v: &[T; N],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(N)?;
        for e in v {
            t.serialize_element(e)?;
        }
        t.end()
    }

    struct ArrayVisitor<T, const N: usize>(PhantomData<T>);

    impl<'de, T: Deserialize<'de>, const N: usize> Visitor<'de> for ArrayVisitor<T, N> {
        type Value = [T; N];
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            write!(f, "an array of exactly {N} elements")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[T; N], A::Error> {
            let mut items = Vec::with_capacity(N);
            while items.len() < N {
                match seq.next_element()? {
                    Some(e) => items.push(e),
                    None => return Err(A::Error::invalid_length(items.len(), &self)),
                }
            }
            if seq.next_element::<serde::de::IgnoredAny>()?.is_some() {
                return Err(A::Error::invalid_length(N + 1, &self));
            }
            items
                .try_into()
                .map_err(|_| A::Error::custom("array length"))
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>, T: Deserialize<'de>, const N: usize>(
        d: D,
    ) -> Result<[T; N], D::Error> {
        d.deserialize_tuple(N, ArrayVisitor::<T, N>(PhantomData))
    }
}
