pub mod ingest;
pub mod live;
pub mod simulate;
