//! The leaves of a scenario file: one `toml::Value` to a checked value, or
//! a message that names what was found. The messages carry no field: the
//! caller knows which key it read.
//!
//! These stay on `toml::Value` rather than serde types because a key may
//! hold one value or a list to sweep, a number or a `"10N"` string, and the
//! messages say which of those was expected and what the file wrote.

use super::method::Method;
use super::sweep::Horizon;
use agent::belief::BeliefMode;

/// A value as the user wrote it, for error messages.
pub(super) fn show(v: &toml::Value) -> String {
    let kind = match v {
        toml::Value::String(_) => "string",
        toml::Value::Integer(_) => "integer",
        toml::Value::Float(_) => "float",
        toml::Value::Boolean(_) => "boolean",
        toml::Value::Datetime(_) => "datetime",
        toml::Value::Array(_) => "array",
        toml::Value::Table(_) => "table",
    };
    let text = match v {
        toml::Value::Table(_) => "{...}".to_string(),
        other => other.to_string(),
    };
    format!("{kind} {text}")
}

pub(super) fn positive(v: &toml::Value) -> Result<u32, String> {
    match v {
        toml::Value::Integer(i) if *i >= 1 && *i <= i64::from(u32::MAX) => Ok(*i as u32),
        v => Err(format!("expected a positive integer, found {}", show(v))),
    }
}

/// One positive integer, or a non-empty list of them (a sweep axis).
pub(super) fn positive_list(v: &toml::Value) -> Result<Vec<u32>, String> {
    match v {
        toml::Value::Array(items) => {
            if items.is_empty() {
                return Err(
                    "expected a positive integer or a non-empty list of them, found an empty list"
                        .to_string(),
                );
            }
            items
                .iter()
                .enumerate()
                .map(|(i, item)| positive(item).map_err(|m| format!("entry {i}: {m}")))
                .collect()
        }
        v => positive(v).map(|n| vec![n]).map_err(|_| {
            format!(
                "expected a positive integer or a list of them, found {}",
                show(v)
            )
        }),
    }
}

/// `horizon`: a number of steps, or a multiple of `N` written `"10N"`.
pub(super) fn horizon(v: &toml::Value) -> Result<Horizon, String> {
    match v {
        toml::Value::Integer(_) => positive(v).map(Horizon::Steps),
        toml::Value::String(s) => {
            let t = s.trim();
            let factor = t.strip_suffix('N').map(|f| f.trim()).map(|f| {
                if f.is_empty() {
                    Ok(1)
                } else {
                    f.parse::<u32>()
                }
            });
            match factor {
                Some(Ok(k)) if k >= 1 => Ok(Horizon::PerPatient(k)),
                _ => Err(format!(
                    "expected a positive integer or a positive multiple of N such as \"10N\", found {}",
                    show(v)
                )),
            }
        }
        v => Err(format!(
            "expected a positive integer or a multiple of N such as \"10N\", found {}",
            show(v)
        )),
    }
}

/// `mechanisms`: a non-empty list of distinct method names.
pub(super) fn mechanisms(v: &toml::Value) -> Result<Vec<Method>, String> {
    let toml::Value::Array(items) = v else {
        return Err(format!(
            "expected a list of mechanism names, found {}",
            show(v)
        ));
    };
    if items.is_empty() {
        return Err("expected at least one mechanism, found an empty list".to_string());
    }
    let mut out: Vec<Method> = Vec::new();
    for (i, item) in items.iter().enumerate() {
        let toml::Value::String(name) = item else {
            return Err(format!(
                "entry {i}: expected a mechanism name, found {}",
                show(item)
            ));
        };
        let method = Method::from_name(name).ok_or_else(|| {
            format!(
                "entry {i}: unknown mechanism \"{name}\" (known: {})",
                Method::names().join(", ")
            )
        })?;
        if out.contains(&method) {
            return Err(format!("entry {i}: mechanism \"{name}\" is listed twice"));
        }
        out.push(method);
    }
    Ok(out)
}

/// `beliefs` (docs/model.md §9): one mode's name, or a non-empty list of
/// distinct names.
pub(super) fn belief_list(v: &toml::Value) -> Result<Vec<BeliefMode>, String> {
    let one = |v: &toml::Value| match v {
        toml::Value::String(s) => s.parse::<BeliefMode>(),
        v => Err(format!(
            "expected a belief mode's name (paper, learned, calibrated), found {}",
            show(v)
        )),
    };
    let list = match v {
        toml::Value::Array(items) if items.is_empty() => {
            return Err("expected at least one belief mode, found []".into())
        }
        toml::Value::Array(items) => items.iter().map(one).collect::<Result<Vec<_>, _>>()?,
        v => vec![one(v)?],
    };
    if let Some(dup) = list
        .iter()
        .enumerate()
        .find_map(|(i, m)| list[..i].contains(m).then_some(m))
    {
        return Err(format!("\"{dup}\" is listed twice"));
    }
    Ok(list)
}
