//! The events the subscribers and the router watch pass to the main task.

use super::error::AuctioneerError;
use protocol::wire::{Demand, Report};
use protocol::PatientId;

/// What the subscribers pass to the main loop, in arrival order.
#[derive(Debug)]
pub(super) enum Inbound {
    /// The step's allocation is published; its outcome is in the open.
    StepDone,
    /// Publishing from the bid subscriber's callback failed.
    Failed(AuctioneerError),
    Report(PatientId, Report),
    /// An answer to a round of the prices, from the patient's own key.
    Demand(PatientId, Demand),
    Joined(PatientId),
    /// A registration was accepted.
    Registered(PatientId),
    Left(PatientId),
    /// After the finish: the patient's agent heard it and is leaving.
    Farewell(PatientId),
    CollectorJoined,
    /// This process lost its router (it is a client), or has it again.
    RouterLost,
    RouterBack,
}
