//! DBCs of cantools' own test corpus that exercise extended multiplexing (`SG_MUL_VAL_` ranges,
//! cascaded `mNM` multiplexors, independent multiplexors), long names and value tables that
//! repeat a label: random frames of every message, decoded by cantools 45.1.0 as the
//! expectation (`scripts/dbc_corpus_peer.py --vectors`). The script runs the whole corpus.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn corpus() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/cantools_corpus")
}

type Key = (u64, String, String);

fn expected(csv: &Path) -> BTreeMap<Key, (f64, Option<String>)> {
    std::fs::read_to_string(csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.splitn(5, ',').collect();
            (
                (f[0].parse().unwrap(), f[1].to_string(), f[2].to_string()),
                (
                    f[3].parse().unwrap(),
                    (!f[4].is_empty()).then(|| f[4].to_string()),
                ),
            )
        })
        .collect()
}

#[test]
fn extended_multiplexing_long_names_and_labels_decode_as_cantools_does() {
    let mut dbcs: Vec<PathBuf> = std::fs::read_dir(corpus())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "dbc"))
        .collect();
    dbcs.sort();
    assert!(dbcs.len() >= 8, "{dbcs:?}");
    for dbc in dbcs {
        let name = dbc.file_stem().unwrap().to_str().unwrap().to_string();
        let (tmp, summary) = common::ingest_with(&dbc.with_extension("log"), &dbc);
        let want = expected(&dbc.with_extension("csv"));
        let got: BTreeMap<Key, (f64, Option<String>)> =
            common::signal_cells(&tmp.path().join("run"))
                .into_iter()
                .map(|c| ((c.line, c.message, c.signal), (c.value, c.label)))
                .collect();
        let missing: Vec<_> = want
            .keys()
            .filter(|k| !got.contains_key(*k))
            .take(3)
            .collect();
        let extra: Vec<_> = got
            .keys()
            .filter(|k| !want.contains_key(*k))
            .take(3)
            .collect();
        assert!(
            missing.is_empty() && extra.is_empty(),
            "{name}: signals cantools decodes and we do not: {missing:?}; the reverse: {extra:?}"
        );
        for (k, (v, label)) in &want {
            let (gv, gl) = &got[k];
            assert!(
                (gv - v).abs() <= 1e-9 * v.abs().max(1e-300),
                "{name} {k:?}: {gv} vs cantools {v}"
            );
            assert_eq!(gl, label, "{name} {k:?}: label");
        }
        assert_eq!(summary.counts.signals, want.len() as u64, "{name}");
        assert!(!want.is_empty(), "{name}: the vectors decode something");
    }
}
