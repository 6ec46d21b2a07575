//! The paper's experiments: the plan of runs ([`plan`]), its resumable execution
//! ([`reproduce`]), success tables from the catalog ([`table`]) with 95 % intervals
//! ([`interval`]), and the report with its plots and findings ([`results`]) and the runs' model
//! reports ([`reports`]); the ledger that carries finished runs from session to session
//! ([`ledger`]).

pub mod interval;
pub mod ledger;
pub mod plan;
pub mod reports;
pub mod reproduce;
pub mod results;
pub mod table;
