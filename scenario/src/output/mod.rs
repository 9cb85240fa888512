//! What the `scenario` command prints and draws: the documents
//! ([`report`]), the figures ([`plot`]) and the ward timeline
//! ([`timeline`]).

pub mod plot;
pub mod report;
pub mod timeline;
