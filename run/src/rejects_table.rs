//! `rejects.parquet`: every log line or record that is not a frame, with why.

use crate::row_group::RowGroup;
use crate::table::take_reserved;
use polars::prelude::*;

/// Column buffers of `rejects.parquet`.
#[derive(Default)]
pub struct RejectColumns {
    line: Vec<u64>,
    reason: Vec<&'static str>,
    detail: Vec<String>,
    raw: Vec<String>,
}

impl RejectColumns {
    /// `line` is the log line or record index, `reason` a stable code (`bad_id`, ...),
    /// `detail` the explanation and `raw` the text as read.
    pub fn push(&mut self, line: u64, reason: &'static str, detail: &str, raw: &str) {
        self.line.push(line);
        self.reason.push(reason);
        self.detail.push(detail.to_string());
        self.raw.push(raw.to_string());
    }
}

impl RowGroup for RejectColumns {
    fn rows(&self) -> usize {
        self.line.len()
    }

    fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        let n = self.line.len();
        let df = DataFrame::new(
            n,
            vec![
                Column::new("line".into(), take_reserved(&mut self.line)),
                Column::new("reason".into(), take_reserved(&mut self.reason)),
                Column::new("detail".into(), take_reserved(&mut self.detail)),
                Column::new("raw".into(), take_reserved(&mut self.raw)),
            ],
        );
        df
    }
}
