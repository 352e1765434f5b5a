//! `serde_yaml` with a memory budget (see the README).

use std::cell::Cell;
use std::fmt;

use serde::de::{self, DeserializeOwned, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde_yaml::value::{Tag, TaggedValue};
use serde_yaml::{Mapping, Value};

/// What one node of a value costs, measured: `Value` itself in a parent whose capacity may have doubled, and
/// a map entry's hash-table share.
const NODE_BYTES: usize = 3 * std::mem::size_of::<Value>();

/// A document may hold this many bytes of values per byte of its text…
pub const BYTES_PER_INPUT_BYTE: usize = 128;
/// …plus this many.
pub const BASE_BUDGET_BYTES: usize = 1 << 20;

/// The budget of a document of `text_len` bytes.
pub fn budget_bytes(text_len: usize) -> usize {
    BYTES_PER_INPUT_BYTE
        .saturating_mul(text_len)
        .saturating_add(BASE_BUDGET_BYTES)
}

/// Parses `text` as `T`, refusing a document whose value would hold more than [`budget_bytes`].
///
/// The document is first built as a budgeted [`Value`] (and dropped), then parsed as `T` by serde_yaml
/// itself, so a type error keeps its line and column.
pub fn from_str<T: DeserializeOwned>(text: &str) -> Result<T, serde_yaml::Error> {
    drop(value_from_str(text)?);
    serde_yaml::from_str(text)
}

/// Parses `text` into a [`Value`] within [`budget_bytes`].
pub fn value_from_str(text: &str) -> Result<Value, serde_yaml::Error> {
    let budget = Budget {
        limit: budget_bytes(text.len()),
        remaining: Cell::new(budget_bytes(text.len())),
    };
    BoundedValue(&budget).deserialize(serde_yaml::Deserializer::from_str(text))
}

struct Budget {
    limit: usize,
    remaining: Cell<usize>,
}

impl Budget {
    /// Takes one node of `extra_bytes` (a string's text) from the budget.
    fn charge<E: de::Error>(&self, extra_bytes: usize) -> Result<(), E> {
        // A node in its parent (a Vec or map entry that may have doubled) and its own allocation.
        let cost = NODE_BYTES + extra_bytes;
        match self.remaining.get().checked_sub(cost) {
            Some(left) => {
                self.remaining.set(left);
                Ok(())
            }
            None => Err(E::custom(format!(
                "the YAML document expands beyond {} bytes ({} per byte of text; repeated aliases?)",
                self.limit, BYTES_PER_INPUT_BYTE
            ))),
        }
    }
}

struct BoundedValue<'a>(&'a Budget);

impl<'de> DeserializeSeed<'de> for BoundedValue<'_> {
    type Value = Value;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for BoundedValue<'_> {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any YAML value")
    }
    fn visit_bool<E: de::Error>(self, v: bool) -> Result<Value, E> {
        self.0.charge(0)?;
        Ok(Value::Bool(v))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Value, E> {
        self.0.charge(0)?;
        Ok(Value::Number(v.into()))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Value, E> {
        self.0.charge(0)?;
        Ok(Value::Number(v.into()))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Value, E> {
        self.0.charge(0)?;
        Ok(Value::Number(v.into()))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<Value, E> {
        self.0.charge(v.len())?;
        Ok(Value::String(v.to_owned()))
    }
    fn visit_string<E: de::Error>(self, v: String) -> Result<Value, E> {
        self.0.charge(v.len())?;
        Ok(Value::String(v))
    }
    fn visit_unit<E: de::Error>(self) -> Result<Value, E> {
        self.0.charge(0)?;
        Ok(Value::Null)
    }
    fn visit_none<E: de::Error>(self) -> Result<Value, E> {
        self.visit_unit()
    }
    fn visit_some<D: de::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        self.0.charge(0)?;
        let mut items = Vec::new();
        while let Some(item) = seq.next_element_seed(BoundedValue(self.0))? {
            items.push(item);
        }
        Ok(Value::Sequence(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        self.0.charge(0)?;
        let mut out = Mapping::new();
        while let Some(key) = map.next_key_seed(BoundedValue(self.0))? {
            let value = map.next_value_seed(BoundedValue(self.0))?;
            out.insert(key, value);
        }
        Ok(Value::Mapping(out))
    }
    fn visit_enum<A: de::EnumAccess<'de>>(self, data: A) -> Result<Value, A::Error> {
        // serde_yaml hands a tagged node (`!tag value`) to visit_enum: the tag is the variant.
        use de::VariantAccess;
        let (tag, variant): (String, _) = data.variant()?;
        self.0.charge(tag.len())?;
        let value = variant.newtype_variant_seed(BoundedValue(self.0))?;
        Ok(Value::Tagged(Box::new(TaggedValue {
            tag: Tag::new(tag),
            value,
        })))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn documents_parse_as_serde_yaml_parses_them() {
        let text =
            "a: &x [1, 2.5, \"three\", true, null]\nb: *x\nc: {d: !tagged 4, e: ~}\n'': []\n";
        assert_eq!(
            value_from_str(text).unwrap(),
            serde_yaml::from_str::<Value>(text).unwrap()
        );
        assert_eq!(value_from_str("").unwrap(), Value::Null);
        #[derive(serde::Deserialize, Debug, PartialEq)]
        struct Node {
            name: String,
            rate_hz: f64,
        }
        assert_eq!(
            from_str::<Node>("name: arbiter\nrate_hz: 50\n").unwrap(),
            Node {
                name: "arbiter".into(),
                rate_hz: 50.0
            }
        );
    }

    #[test]
    fn syntax_and_type_errors_keep_their_place() {
        let e = value_from_str("a: [1, 2\nb: 3\n").unwrap_err();
        assert!(e.location().is_some(), "{e}");
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct Rate {
            rate_hz: f64,
        }
        let e = from_str::<Rate>("\nrate_hz: fast\n").unwrap_err();
        assert_eq!(e.location().map(|l| l.line()), Some(2), "{e}");
    }
}
