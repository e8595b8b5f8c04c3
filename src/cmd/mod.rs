pub mod campaign;
pub mod compare;
pub mod export;
pub mod ingest;
pub mod live;
pub mod risk;
pub mod simulate;
pub mod synth;
