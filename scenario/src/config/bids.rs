//! Explicit bid matrices for `scenario allocate`: one step's bids written by
//! hand, as in the paper's worked examples.
//!
//! ```json
//! {"bids": [[7, 8, 9, 10], [1, 3, null, 7]],
//!  "attributes": [{"health": "sick", "criticality": 1.5}, ...]}
//! ```
//!
//! Rows are patients in arrival order, columns resources, `null` for no bid.
//! `attributes` (one per row) is needed only by `sickest-first`; `fcfs`
//! serves by row order.

use protocol::input::InputError;
use protocol::{Bid, Health, PublicAttributes};
use serde_json::Value;
use std::path::Path;

/// A validated bid matrix.
#[derive(Clone, Debug, PartialEq)]
pub struct BidMatrix {
    pub n_patients: usize,
    pub n_resources: usize,
    pub bids: Vec<Bid>,
    pub attributes: Option<Vec<PublicAttributes>>,
}

impl BidMatrix {
    /// The amount patient `p` bid on resource `r`, if it did.
    pub fn amount(&self, patient: u32, resource: u32) -> Option<f64> {
        self.bids
            .iter()
            .find(|b| b.patient == patient && b.resource == resource)
            .map(|b| b.amount)
    }

    pub fn load(path: &Path) -> Result<BidMatrix, InputError> {
        let text = std::fs::read_to_string(path).map_err(|e| InputError {
            file: path.to_path_buf(),
            field: None,
            message: format!("cannot read the file: {e}"),
        })?;
        BidMatrix::parse(&text, path)
    }

    pub fn parse(text: &str, path: &Path) -> Result<BidMatrix, InputError> {
        let err = |field: Option<String>, message: String| InputError {
            file: path.to_path_buf(),
            field,
            message,
        };
        let value: Value = serde_json::from_str(&quote_non_finite(text)).map_err(|e| {
            err(
                None,
                format!(
                    "not valid JSON at line {} column {}: {e}",
                    e.line(),
                    e.column()
                ),
            )
        })?;
        let Value::Object(map) = value else {
            return Err(err(
                None,
                format!(
                    "expected an object with a `bids` field, found {}",
                    show(&value)
                ),
            ));
        };
        for key in map.keys() {
            if key != "bids" && key != "attributes" {
                return Err(err(
                    Some(key.clone()),
                    "unknown field (known fields: bids, attributes)".to_string(),
                ));
            }
        }
        let rows = match map.get("bids") {
            None => return Err(err(Some("bids".into()), "missing".into())),
            Some(Value::Array(rows)) if !rows.is_empty() => rows,
            Some(v) => {
                return Err(err(
                    Some("bids".into()),
                    format!("expected a non-empty list of rows, found {}", show(v)),
                ))
            }
        };
        let mut bids = Vec::new();
        let mut n_resources = None;
        for (i, row) in rows.iter().enumerate() {
            let field = Some(format!("bids[{i}]"));
            let Value::Array(cells) = row else {
                return Err(err(
                    field,
                    format!("expected a row (a list), found {}", show(row)),
                ));
            };
            let expected = *n_resources.get_or_insert(cells.len());
            if cells.is_empty() {
                return Err(err(field, "a row needs at least one column".into()));
            }
            if cells.len() != expected {
                return Err(err(
                    field,
                    format!(
                        "row has {} columns but row 0 has {expected}: rows must all be as long",
                        cells.len()
                    ),
                ));
            }
            for (j, cell) in cells.iter().enumerate() {
                let field = Some(format!("bids[{i}][{j}]"));
                match cell {
                    Value::Null => {}
                    Value::Number(n) => match n.as_f64() {
                        Some(amount) if amount.is_finite() => bids.push(Bid {
                            patient: i as u32,
                            resource: j as u32,
                            amount,
                        }),
                        _ => return Err(err(field, format!("{n} is not a finite number"))),
                    },
                    Value::String(s) if NON_FINITE.contains(&s.as_str()) => {
                        return Err(err(field, format!("{s} is not a finite number")))
                    }
                    other => {
                        return Err(err(
                            field,
                            format!("expected a number or null, found {}", show(other)),
                        ))
                    }
                }
            }
        }
        let n_patients = rows.len();
        let attributes = match map.get("attributes") {
            None => None,
            Some(Value::Array(items)) => {
                if items.len() != n_patients {
                    return Err(err(
                        Some("attributes".into()),
                        format!(
                            "has {} entries but `bids` has {n_patients} rows",
                            items.len()
                        ),
                    ));
                }
                let mut out = Vec::with_capacity(items.len());
                for (i, item) in items.iter().enumerate() {
                    out.push(attribute(item, i).map_err(|(f, m)| err(Some(f), m))?);
                }
                Some(out)
            }
            Some(v) => {
                return Err(err(
                    Some("attributes".into()),
                    format!(
                        "expected a list of {{\"health\", \"criticality\"}} objects, found {}",
                        show(v)
                    ),
                ))
            }
        };
        Ok(BidMatrix {
            n_patients,
            n_resources: n_resources.unwrap_or(0),
            bids,
            attributes,
        })
    }
}

fn attribute(item: &Value, i: usize) -> Result<PublicAttributes, (String, String)> {
    let field = |k: &str| format!("attributes[{i}].{k}");
    let Value::Object(map) = item else {
        return Err((
            format!("attributes[{i}]"),
            format!("expected an object, found {}", show(item)),
        ));
    };
    for key in map.keys() {
        if key != "health" && key != "criticality" {
            return Err((
                field(key),
                "unknown field (known fields: health, criticality)".into(),
            ));
        }
    }
    let health = match map.get("health") {
        Some(Value::String(s)) => {
            Health::ALL
                .into_iter()
                .find(|h| h.name() == s)
                .ok_or_else(|| {
                    (
                        field("health"),
                        format!("expected healthy, sick or critical, found \"{s}\""),
                    )
                })?
        }
        Some(v) => {
            return Err((
                field("health"),
                format!("expected healthy, sick or critical, found {}", show(v)),
            ))
        }
        None => return Err((field("health"), "missing".into())),
    };
    let criticality = match map.get("criticality") {
        None => 1.0,
        Some(Value::Number(n)) if n.as_f64().is_some_and(f64::is_finite) => {
            n.as_f64().unwrap_or(1.0)
        }
        Some(v) => {
            return Err((
                field("criticality"),
                format!("expected a finite number, found {}", show(v)),
            ))
        }
    };
    Ok(PublicAttributes {
        arrival: i as u32,
        health,
        criticality,
    })
}

const NON_FINITE: [&str; 5] = ["NaN", "Infinity", "-Infinity", "inf", "-inf"];

/// JSON has no NaN or infinity, but people write them. Bare `NaN`,
/// `Infinity` and `-Infinity` outside strings are quoted here so that the
/// error can name the cell they stand in, instead of a parser position.
fn quote_non_finite(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut in_string = false;
    let mut escaped = false;
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_string {
            out.push(c);
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
            rest = &rest[c.len_utf8()..];
            continue;
        }
        if c == '"' {
            in_string = true;
            out.push(c);
            rest = &rest[1..];
            continue;
        }
        if let Some(token) = ["-Infinity", "Infinity", "NaN"]
            .into_iter()
            .find(|t| rest.starts_with(t))
        {
            out.push('"');
            out.push_str(token);
            out.push('"');
            rest = &rest[token.len()..];
            continue;
        }
        out.push(c);
        rest = &rest[c.len_utf8()..];
    }
    out
}

fn show(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("boolean {b}"),
        Value::Number(n) => format!("number {n}"),
        Value::String(s) => format!("string \"{s}\""),
        Value::Array(_) => "a list".into(),
        Value::Object(_) => "an object".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<BidMatrix, String> {
        BidMatrix::parse(text, Path::new("b.json")).map_err(|e| e.to_string())
    }

    #[test]
    fn nulls_are_no_bids() {
        let m = parse(r#"{"bids": [[1, null], [null, 2.5]]}"#).expect("valid");
        assert_eq!(m.n_patients, 2);
        assert_eq!(m.n_resources, 2);
        assert_eq!(m.bids.len(), 2);
        assert_eq!(m.amount(1, 1), Some(2.5));
        assert_eq!(m.amount(0, 1), None);
    }

    #[test]
    fn bad_matrices_name_the_cell() {
        let cases: &[(&str, &[&str])] = &[
            (
                r#"{"bids": [[1, 2], [3]]}"#,
                &["b.json", "`bids[1]`", "1 columns", "row 0 has 2"],
            ),
            (r#"{"bids": [[1, NaN]]}"#, &["`bids[0][1]`", "NaN"]),
            (r#"{"bids": [[1, "NaN"]]}"#, &["`bids[0][1]`", "NaN"]),
            (r#"{"bids": [[-Infinity]]}"#, &["`bids[0][0]`", "-Infinity"]),
            (r#"{"bids": [[1, "x"]]}"#, &["`bids[0][1]`", "string \"x\""]),
            (r#"{"bids": []}"#, &["`bids`", "non-empty"]),
            (r#"{"bid": [[1]]}"#, &["`bid`", "unknown field"]),
            (
                r#"{"bids": [[1]], "attributes": [{"health": "ill"}]}"#,
                &["`attributes[0].health`", "\"ill\""],
            ),
            (
                r#"{"bids": [[1]], "attributes": []}"#,
                &["`attributes`", "0 entries"],
            ),
            (r#"{"bids": [[1]"#, &["b.json", "not valid JSON", "line 1"]),
        ];
        for (text, words) in cases {
            let msg = parse(text).expect_err(text);
            assert!(!msg.contains('\n'), "one line: {msg}");
            for w in *words {
                assert!(msg.contains(w), "{text}: {msg:?} lacks {w:?}");
            }
        }
    }

    #[test]
    fn nan_inside_a_string_key_is_left_alone() {
        assert_eq!(quote_non_finite(r#"{"NaN": NaN}"#), r#"{"NaN": "NaN"}"#);
    }
}
