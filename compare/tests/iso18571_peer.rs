//! Our ISO/TS 18571 rating against the TU Graz peer (`objective-rating-metrics` 1.3 from PyPI):
//! vectors made by `scripts/peer_iso18571.py`.

use guidance_compare::iso18571;

#[test]
fn every_score_matches_the_peer() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/peers/iso18571.json"
    ))
    .unwrap();
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let pairs = doc["pairs"].as_array().unwrap();
    assert!(pairs.len() >= 6);
    let vec = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    for p in pairs {
        let name = p["name"].as_str().unwrap();
        let r = iso18571::rate(&vec(&p["reference"]), &vec(&p["comparison"])).unwrap();
        for (what, ours) in [
            ("corridor", r.corridor),
            ("phase", r.phase),
            ("magnitude", r.magnitude),
            ("slope", r.slope),
            ("overall", r.overall),
        ] {
            let peer = p[what].as_f64().unwrap();
            assert!(
                (ours - peer).abs() < 1e-9,
                "{name} {what}: ours {ours}, peer {peer}"
            );
        }
        assert_eq!(
            r.shift_samples.unsigned_abs(),
            p["shift_samples_abs"].as_u64().unwrap(),
            "{name} shift"
        );
    }
}
