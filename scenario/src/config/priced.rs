//! The tâtonnement's settings (`beliefs = "priced"`, docs/model.md
//! "Priced beliefs"): the scenario file's `[priced]` table.

use super::raw::{self, Deferred};
use super::values::show;
use protocol::prices::{Plan, PriceSettings};

/// `[priced]`: the defaults when the file has none. A refusal names its
/// field (`priced.rounds`).
pub(super) fn read(
    table: Option<&Deferred<raw::Priced>>,
) -> Result<PriceSettings, (String, String)> {
    let mut settings = PriceSettings::default();
    let Some(table) = table else {
        return Ok(settings);
    };
    let t = table.open("priced")?;
    let field = |key: &str| format!("priced.{key}");
    let count =
        |v: Option<&toml::Value>, key: &str, least: i64| -> Result<Option<u32>, (String, String)> {
            match v {
                None => Ok(None),
                Some(toml::Value::Integer(i)) if *i >= least && *i <= i64::from(u32::MAX) => {
                    Ok(Some(*i as u32))
                }
                Some(v) => Err((
                    field(key),
                    format!("expected an integer of at least {least}, found {}", show(v)),
                )),
            }
        };
    if let Some(every) = count(t.every.as_deref(), "every", 0)? {
        settings.every = every;
    }
    if let Some(rounds) = count(t.rounds.as_deref(), "rounds", 1)? {
        settings.rounds = rounds;
    }
    match t.step.as_deref() {
        None => {}
        Some(toml::Value::Float(f)) => settings.step = *f,
        Some(toml::Value::Integer(i)) => settings.step = *i as f64,
        Some(v) => {
            return Err((
                field("step"),
                format!("expected a positive number, found {}", show(v)),
            ))
        }
    }
    match t.plan.as_deref() {
        None => {}
        Some(toml::Value::String(p)) if p == "relaxed" => settings.plan = Plan::Relaxed,
        Some(toml::Value::String(p)) if p == "belief" => settings.plan = Plan::Belief,
        Some(v) => {
            return Err((
                field("plan"),
                format!("expected \"relaxed\" or \"belief\", found {}", show(v)),
            ))
        }
    }
    if let Some(message) = settings.invalid() {
        let key = message.split(' ').next().unwrap_or("priced").to_string();
        return Err((field(&key), message));
    }
    Ok(settings)
}
