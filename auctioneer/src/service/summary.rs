//! How the run went: what [`super::run`] returns.

use protocol::{Grant, PatientId};

/// How the run went.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    pub steps: u32,
    /// Every grant, as `(step, grant)`, in step then patient order.
    pub allocations: Vec<(u32, Grant)>,
    /// Patients out for good (away for longer than the grace period), with
    /// the step.
    pub departed: Vec<(PatientId, u32)>,
    pub dropped: u64,
    pub ignored: u64,
    /// Whether the run made every step it could; if not, why.
    pub complete: bool,
    pub reason: Option<String>,
    /// The step this process started from (0, or where a resume began).
    pub resumed_at: u32,
}
