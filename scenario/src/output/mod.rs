//! What the `scenario` command prints and draws: the documents
//! ([`report`]), the figures ([`plot`]), the ward timeline
//! ([`timeline`]) and a shard's partial result file with the merge of
//! several ([`partial`]).

pub mod partial;
pub mod plot;
pub mod report;
pub mod timeline;
