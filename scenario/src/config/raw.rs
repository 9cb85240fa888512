//! The shape of a scenario file: which tables and keys exist, declared once
//! by serde structs (docs/model.md §7.1 lists the keys, §10 the ward's
//! tables, §10.3 the named conditions).
//!
//! The leaves stay TOML values ([`Leaf`]): what a key may hold (one value
//! or a list to sweep, `"10N"`, one value or one per resource) and the
//! message for a wrong one are the validation's (`values`, `uct`, `ward`),
//! which reads each leaf with the type it expects and names what the file
//! wrote.
//!
//! A nested table is a [`Deferred`]: kept as written and opened when the
//! validation reaches it, so that a file with several faults is refused for
//! the one met first, in the order the validation checks the keys, and
//! a table of the wrong type or with an unknown key gets the same message
//! wherever it sits. The structs do not `deny_unknown_fields`: serde would
//! word that refusal its own way, so [`Deferred::open`] checks the table's
//! keys against the ones its struct declares, and names the first in
//! sorted order with the list of the known ones.

use super::tree::{Leaf, Tree};
use super::values::show;
use serde::de::{self, DeserializeOwned, Visitor};
use serde::Deserialize;
use std::fmt;
use std::marker::PhantomData;

/// The top level of a scenario file. The field order is the order the
/// message for an unknown key lists them.
#[derive(Debug, Deserialize)]
pub(super) struct Scenario {
    pub name: Option<Leaf>,
    pub patients: Option<Leaf>,
    pub resources: Option<Leaf>,
    pub conditions: Option<Leaf>,
    pub pathway_length: Option<Leaf>,
    pub horizon: Option<Leaf>,
    pub draws: Option<Leaf>,
    pub trials: Option<Leaf>,
    pub mechanisms: Option<Leaf>,
    pub seed: Option<Leaf>,
    pub uct: Option<Deferred<Uct>>,
    pub beliefs: Option<Leaf>,
    pub priced: Option<Deferred<Priced>>,
    pub ward: Option<Deferred<Ward>>,
    pub arrivals: Option<Deferred<Arrivals>>,
}

/// `[uct]`: UCT's search (docs/model.md §6.3).
#[derive(Debug, Deserialize)]
pub(super) struct Uct {
    pub rollouts: Option<Leaf>,
    pub milliseconds: Option<Leaf>,
    pub exploration: Option<Leaf>,
    pub threads: Option<Leaf>,
    pub trials: Option<Leaf>,
}

/// `[priced]`: the tâtonnement's settings (docs/model.md "Priced
/// beliefs").
#[derive(Debug, Deserialize)]
pub(super) struct Priced {
    pub every: Option<Leaf>,
    pub rounds: Option<Leaf>,
    pub step: Option<Leaf>,
    pub plan: Option<Leaf>,
}

/// `[ward]`: the resources beyond the paper's (docs/model.md §10.1, §10.2)
/// and the named conditions (§10.3).
#[derive(Debug, Deserialize)]
pub(super) struct Ward {
    pub copies: Option<Leaf>,
    pub durations: Option<Leaf>,
    pub names: Option<Leaf>,
    pub precedence: Option<Leaf>,
    pub condition: Option<Deferred<Vec<Deferred<Condition>>>>,
}

/// `[arrivals]`: fixed steps or a Poisson rate (docs/model.md §10).
#[derive(Debug, Deserialize)]
pub(super) struct Arrivals {
    pub steps: Option<Leaf>,
    pub rate: Option<Leaf>,
}

/// One `[[ward.condition]]` (docs/model.md §10.3). `after` is a table too,
/// but its keys are the file's resource names: a leaf.
#[derive(Debug, Deserialize)]
pub(super) struct Condition {
    pub name: Option<Leaf>,
    pub pathway: Option<Leaf>,
    pub after: Option<Leaf>,
    pub criticality: Option<Leaf>,
    pub share: Option<Leaf>,
}

/// A value of the shape `T`, kept as the file wrote it until the
/// validation reaches it ([`Deferred::open`], [`Deferred::read`]). Reading
/// it into the enclosing struct never fails, whatever it holds.
pub(super) struct Deferred<T> {
    value: toml::Value,
    shape: PhantomData<fn() -> T>,
}

impl<T> fmt::Debug for Deferred<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple("Deferred").field(&self.value).finish()
    }
}

impl<'de, T> Deserialize<'de> for Deferred<T> {
    fn deserialize<D: de::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        Leaf::deserialize(deserializer).map(|Leaf(value)| Deferred::new(value))
    }
}

impl<T> Deferred<T> {
    pub(super) fn new(value: toml::Value) -> Deferred<T> {
        Deferred {
            value,
            shape: PhantomData,
        }
    }

    /// The value as written, for the checks and messages the shape does
    /// not make.
    pub(super) fn value(&self) -> &toml::Value {
        &self.value
    }
}

impl<T: DeserializeOwned> Deferred<T> {
    /// The value as `T`; a value that does not fit is refused at its key
    /// path under `at` (`ward.condition[1].name`), as serde found it.
    pub(super) fn read(&self, at: &str) -> Result<T, (String, String)> {
        serde_path_to_error::deserialize(Tree(&self.value)).map_err(|e| {
            let path = e.path().to_string();
            (under(at, &path), e.into_inner().to_string())
        })
    }

    /// The table of shape `T` at `at`: refused when the value is no table,
    /// or for its first key (in sorted order: `toml::Table` is a BTreeMap)
    /// that `T` does not declare.
    pub(super) fn open(&self, at: &str) -> Result<T, (String, String)> {
        let toml::Value::Table(table) = &self.value else {
            return Err((
                at.to_string(),
                format!("expected a table, found {}", show(&self.value)),
            ));
        };
        let known = keys::<T>();
        if let Some(key) = table.keys().find(|k| !known.contains(&k.as_str())) {
            return Err((
                under(at, key),
                format!("unknown field (known fields: {})", known.join(", ")),
            ));
        }
        self.read(at)
    }

    /// The keys `T` declares, read ahead of the table's own checks (an
    /// unknown key is left for [`Deferred::open`] to refuse); `None` when
    /// the value is no table.
    pub(super) fn peek(&self) -> Option<T> {
        match &self.value {
            toml::Value::Table(_) => self.read("").ok(),
            _ => None,
        }
    }
}

/// `path` (serde's, `.` for the value itself) under the field `at`.
fn under(at: &str, path: &str) -> String {
    match (at, path) {
        (at, ".") => at.to_string(),
        ("", path) => path.to_string(),
        (at, path) if path.starts_with('[') => format!("{at}{path}"),
        (at, path) => format!("{at}.{path}"),
    }
}

/// The keys the struct `T` declares, in declaration order: the field names
/// its derived `Deserialize` hands to `deserialize_struct`, so that the
/// struct stays the only list of them. Empty for a `T` that is no struct.
fn keys<T: DeserializeOwned>() -> &'static [&'static str] {
    let mut fields: &'static [&'static str] = &[];
    // The deserializer stops `T` as soon as it has the names: the result
    // is always that stop.
    let _stopped = T::deserialize(FieldNames(&mut fields));
    fields
}

/// A deserializer that records the field names a struct asks for, and
/// gives it nothing.
struct FieldNames<'a>(&'a mut &'static [&'static str]);

/// Why [`FieldNames`] stopped: it has the names, or `T` is no struct.
#[derive(Debug)]
struct Stop;

impl fmt::Display for Stop {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("only the field names are read")
    }
}

impl std::error::Error for Stop {}

impl de::Error for Stop {
    fn custom<M: fmt::Display>(_: M) -> Stop {
        Stop
    }
}

impl<'de> de::Deserializer<'de> for FieldNames<'_> {
    type Error = Stop;

    fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Stop> {
        Err(Stop)
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        fields: &'static [&'static str],
        _: V,
    ) -> Result<V::Value, Stop> {
        *self.0 = fields;
        Err(Stop)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string
        bytes byte_buf option unit unit_struct newtype_struct seq tuple
        tuple_struct map enum identifier ignored_any
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value(text: &str) -> toml::Value {
        toml::Value::Table(text.parse().expect("toml"))
    }

    #[test]
    fn the_structs_declare_the_keys_in_the_order_the_messages_list_them() {
        let cases: &[(&[&str], &[&str])] = &[
            (
                keys::<Scenario>(),
                &[
                    "name",
                    "patients",
                    "resources",
                    "conditions",
                    "pathway_length",
                    "horizon",
                    "draws",
                    "trials",
                    "mechanisms",
                    "seed",
                    "uct",
                    "beliefs",
                    "priced",
                    "ward",
                    "arrivals",
                ],
            ),
            (keys::<Priced>(), &["every", "rounds", "step", "plan"]),
            (
                keys::<Uct>(),
                &[
                    "rollouts",
                    "milliseconds",
                    "exploration",
                    "threads",
                    "trials",
                ],
            ),
            (
                keys::<Ward>(),
                &["copies", "durations", "names", "precedence", "condition"],
            ),
            (keys::<Arrivals>(), &["steps", "rate"]),
            (
                keys::<Condition>(),
                &["name", "pathway", "after", "criticality", "share"],
            ),
            (keys::<Vec<Deferred<Condition>>>(), &[]),
        ];
        for (found, expected) in cases {
            assert_eq!(found, expected);
        }
    }

    #[test]
    fn open_refuses_a_non_table_and_the_first_unknown_key_in_sorted_order() {
        // (the table's text, where it sits, the field and message refused)
        let cases: &[(&str, &str, &str, &str)] = &[
            (
                "zeta = 1\nalpha = 2\nrate = 1",
                "arrivals",
                "arrivals.alpha",
                "unknown field (known fields: steps, rate)",
            ),
            (
                "b = 1\na = 1",
                "",
                "a",
                "unknown field (known fields: steps, rate)",
            ),
            (
                "x = 1",
                "ward.condition[2]",
                "ward.condition[2].x",
                "unknown field (known fields: steps, rate)",
            ),
        ];
        for (text, at, field, message) in cases {
            let refused = Deferred::<Arrivals>::new(value(text))
                .open(at)
                .expect_err(text);
            assert_eq!(refused, (field.to_string(), message.to_string()), "{text}");
        }
        let refused = Deferred::<Arrivals>::new(toml::Value::Integer(3))
            .open("arrivals")
            .expect_err("not a table");
        assert_eq!(
            refused,
            (
                "arrivals".to_string(),
                "expected a table, found integer 3".to_string()
            )
        );
        let opened = Deferred::<Arrivals>::new(value("rate = [1, 2]"))
            .open("arrivals")
            .expect("known keys");
        assert_eq!(
            opened.rate.as_deref(),
            Some(&toml::Value::Array(vec![1.into(), 2.into()]))
        );
        assert!(opened.steps.is_none());
    }

    #[test]
    fn peek_reads_the_declared_keys_of_a_table_past_unknown_ones() {
        let ward = Deferred::<Ward>::new(value("beds = 3\nnames = [\"a\"]"))
            .peek()
            .expect("a table");
        assert_eq!(
            ward.names.as_deref(),
            Some(&toml::Value::Array(vec!["a".into()]))
        );
        assert!(ward.condition.is_none());
        assert!(Deferred::<Ward>::new(toml::Value::Integer(3))
            .peek()
            .is_none());
    }

    /// A shape serde refuses is refused at its key path, under the field
    /// the value sits at.
    #[test]
    fn read_names_the_key_path_of_a_value_that_does_not_fit() {
        #[derive(Debug, Deserialize)]
        #[allow(dead_code)]
        struct Strict {
            list: Vec<Counted>,
        }
        #[derive(Debug, Deserialize)]
        #[allow(dead_code)]
        struct Counted {
            count: u32,
        }
        let cases: &[(&str, &str, &str, &str)] = &[
            (
                "list = [{ count = 1 }, { count = \"two\" }]",
                "uct",
                "uct.list[1].count",
                "invalid type: string \"two\", expected u32",
            ),
            (
                "list = 3",
                "",
                "list",
                "invalid type: integer `3`, expected a sequence",
            ),
            ("", "ward", "ward", "missing field `list`"),
        ];
        for (text, at, field, message) in cases {
            let refused = Deferred::<Strict>::new(value(text))
                .read(at)
                .expect_err(text);
            assert_eq!(refused, (field.to_string(), message.to_string()), "{text}");
        }
        let refused = Deferred::<Vec<Deferred<Condition>>>::new(toml::Value::Integer(3))
            .read("ward.condition")
            .expect_err("not a list");
        assert_eq!(refused.0, "ward.condition");
    }
}
