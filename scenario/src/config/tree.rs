//! Serde over a parsed TOML tree that keeps every leaf as the file wrote it.
//!
//! toml's own `Deserializer` for `toml::Value` hands a datetime over as a
//! string, so a raw struct read through it would see `1979-05-27` where the
//! file has a datetime, and a message would say "found string". [`Tree`]
//! reads a `toml::Value` for serde without that loss, and [`Leaf`] is the
//! value it gives back: the two agree on how a datetime travels (a newtype
//! around its text), which nothing else reads.

use serde::de::value::{MapDeserializer, SeqDeserializer};
use serde::de::{self, Deserialize, IntoDeserializer, Visitor};
use std::fmt;
use std::ops::Deref;

/// The errors of a [`Tree`]: serde's plain ones.
pub(super) type Error = de::value::Error;

/// A parsed TOML value, read by serde.
#[derive(Clone, Copy, Debug)]
pub(super) struct Tree<'a>(pub &'a toml::Value);

impl<'de> de::Deserializer<'de> for Tree<'_> {
    type Error = Error;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
        match self.0 {
            toml::Value::Boolean(b) => visitor.visit_bool(*b),
            toml::Value::Integer(i) => visitor.visit_i64(*i),
            toml::Value::Float(x) => visitor.visit_f64(*x),
            toml::Value::String(s) => visitor.visit_str(s),
            toml::Value::Datetime(d) => {
                visitor.visit_newtype_struct(d.to_string().into_deserializer())
            }
            toml::Value::Array(items) => {
                visitor.visit_seq(SeqDeserializer::new(items.iter().map(Tree)))
            }
            toml::Value::Table(table) => visitor.visit_map(MapDeserializer::new(
                table.iter().map(|(k, v)| (k.as_str(), Tree(v))),
            )),
        }
    }

    // A key that is present is `Some`: a missing one never reaches here.
    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
        visitor.visit_some(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string
        bytes byte_buf unit unit_struct newtype_struct seq tuple tuple_struct
        map struct enum identifier ignored_any
    }
}

impl<'de, 'a> IntoDeserializer<'de, Error> for Tree<'a> {
    type Deserializer = Tree<'a>;

    fn into_deserializer(self) -> Tree<'a> {
        self
    }
}

/// A value as the file wrote it, read through a [`Tree`].
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Leaf(pub toml::Value);

impl Deref for Leaf {
    type Target = toml::Value;

    fn deref(&self) -> &toml::Value {
        &self.0
    }
}

impl<'de> Deserialize<'de> for Leaf {
    fn deserialize<D: de::Deserializer<'de>>(deserializer: D) -> Result<Leaf, D::Error> {
        deserializer.deserialize_any(LeafVisitor).map(Leaf)
    }
}

struct LeafVisitor;

impl<'de> Visitor<'de> for LeafVisitor {
    type Value = toml::Value;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a TOML value")
    }

    fn visit_bool<E>(self, b: bool) -> Result<toml::Value, E> {
        Ok(toml::Value::Boolean(b))
    }

    fn visit_i64<E>(self, i: i64) -> Result<toml::Value, E> {
        Ok(toml::Value::Integer(i))
    }

    fn visit_f64<E>(self, x: f64) -> Result<toml::Value, E> {
        Ok(toml::Value::Float(x))
    }

    fn visit_str<E>(self, s: &str) -> Result<toml::Value, E> {
        Ok(toml::Value::String(s.to_string()))
    }

    fn visit_newtype_struct<D: de::Deserializer<'de>>(
        self,
        deserializer: D,
    ) -> Result<toml::Value, D::Error> {
        let text = String::deserialize(deserializer)?;
        text.parse()
            .map(toml::Value::Datetime)
            .map_err(de::Error::custom)
    }

    fn visit_seq<A: de::SeqAccess<'de>>(self, mut seq: A) -> Result<toml::Value, A::Error> {
        let mut items = Vec::new();
        while let Some(Leaf(item)) = seq.next_element()? {
            items.push(item);
        }
        Ok(toml::Value::Array(items))
    }

    fn visit_map<A: de::MapAccess<'de>>(self, mut map: A) -> Result<toml::Value, A::Error> {
        let mut table = toml::Table::new();
        while let Some((key, Leaf(value))) = map.next_entry::<String, Leaf>()? {
            table.insert(key, value);
        }
        Ok(toml::Value::Table(table))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kind of value, nested too, comes back as it was: toml's own
    /// `Value` deserializer would turn the datetimes into strings.
    #[test]
    fn a_leaf_read_through_a_tree_is_the_value_as_written() {
        let text = r#"
flag = true
count = -3
rate = 0.25
nan = nan
name = "x"
when = 1979-05-27T07:32:00.5-07:00
day = 1979-05-27
time = 07:32:00
list = [1, "a", [2.5], { at = 1979-05-27 }]
table = { inner = { deep = 00:00:01 } }
empty = {}
"#;
        let value = toml::Value::Table(text.parse().expect("toml"));
        let Leaf(read) = Leaf::deserialize(Tree(&value)).expect("reads");
        // NaN is no NaN's equal: compare what the messages show.
        assert_eq!(read.to_string(), value.to_string());
        let toml::Value::Table(read) = read else {
            panic!("a table")
        };
        for key in ["when", "day", "time"] {
            assert!(read[key].is_datetime(), "{key}: {:?}", read[key]);
        }
        assert!(read["list"][3]["at"].is_datetime());
        assert!(read["table"]["inner"]["deep"].is_datetime());
        let lossy: toml::Value = value.clone().try_into().expect("reads");
        assert!(lossy["when"].is_str(), "the loss this module avoids");
    }
}
