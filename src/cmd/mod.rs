pub mod ingest;
pub mod live;
