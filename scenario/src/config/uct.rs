//! UCT's settings (docs/model.md §6.3): the scenario file's `[uct]` table,
//! and the populations a tree can key.

use super::raw::{self, Deferred};
use super::values::show;

/// How much search one decision gets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Budget {
    /// A fixed number of rollouts (iterations): deterministic.
    Rollouts(u64),
    /// Wall-clock milliseconds: as many rollouts as fit.
    Millis(u64),
}

/// UCT's settings (the scenario file's `[uct]` table).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UctConfig {
    pub budget: Budget,
    /// The UCB1 exploration constant `c`, in units of the spread of returns.
    pub exploration: f64,
    /// Independent trees searched in parallel (root parallelism).
    pub threads: u32,
    /// Run UCT on only the first this-many trials of each draw (the paper ran
    /// 10 UCT trials against 100 for the auctions); `None`: all of them.
    pub trials: Option<u32>,
}

impl Default for UctConfig {
    fn default() -> UctConfig {
        UctConfig {
            budget: Budget::Rollouts(1000),
            exploration: 1.0,
            threads: 1,
            trials: None,
        }
    }
}

/// The most patients a tree can key (two bits of health each in a `u128`).
pub const MAX_PATIENTS: usize = 64;

/// Refuses populations UCT cannot key: more than [`MAX_PATIENTS`].
pub fn check_patients(patients: u32) -> Result<(), String> {
    if patients as usize > MAX_PATIENTS {
        Err(format!(
            "{patients} patients: uct supports at most {MAX_PATIENTS}"
        ))
    } else {
        Ok(())
    }
}

/// `[uct]`: the defaults when the file has none. A refusal names its field
/// (`uct.threads`).
pub(super) fn read(table: Option<&Deferred<raw::Uct>>) -> Result<UctConfig, (String, String)> {
    let mut config = UctConfig::default();
    let Some(table) = table else {
        return Ok(config);
    };
    let t = table.open("uct")?;
    let field = |key: &str| format!("uct.{key}");
    let count = |v: Option<&toml::Value>, key: &str| -> Result<Option<u64>, (String, String)> {
        match v {
            None => Ok(None),
            Some(toml::Value::Integer(i)) if *i >= 1 => Ok(Some(*i as u64)),
            Some(v) => Err((
                field(key),
                format!("expected a positive integer, found {}", show(v)),
            )),
        }
    };
    config.budget = match (
        count(t.rollouts.as_deref(), "rollouts")?,
        count(t.milliseconds.as_deref(), "milliseconds")?,
    ) {
        (Some(_), Some(_)) => {
            return Err((
                field("milliseconds"),
                "give either `rollouts` or `milliseconds`, not both".into(),
            ))
        }
        (Some(n), None) => Budget::Rollouts(n),
        (None, Some(ms)) => Budget::Millis(ms),
        (None, None) => config.budget,
    };
    match t.exploration.as_deref() {
        None => {}
        Some(toml::Value::Float(f)) if f.is_finite() && *f >= 0.0 => config.exploration = *f,
        Some(toml::Value::Integer(i)) if *i >= 0 => config.exploration = *i as f64,
        Some(v) => {
            return Err((
                field("exploration"),
                format!("expected a non-negative number, found {}", show(v)),
            ))
        }
    }
    if let Some(n) = count(t.trials.as_deref(), "trials")? {
        config.trials =
            Some(u32::try_from(n).map_err(|_| (field("trials"), format!("{n} is too large")))?);
    }
    if let Some(n) = count(t.threads.as_deref(), "threads")? {
        config.threads =
            u32::try_from(n).map_err(|_| (field("threads"), format!("{n} is too large")))?;
    }
    Ok(config)
}
