//! The model report (docs/model-report.md): a model measured part by part against the truth
//! on episodes it never trained on. [`probe`] runs the model over recorded episodes, [`figures`]
//! turns predictions and outcomes into the report's statistics, [`readout`] asks what the latent
//! knows of the objects' positions, and [`report`] assembles and renders them; [`starts`] sorts
//! the evaluation episodes by how far they started. It sits above `model` and `data` and below
//! `runs`, which writes it at each evaluation and for `learn diagnose`.

pub mod figures;
pub mod probe;
pub mod readout;
pub mod report;
pub mod starts;
