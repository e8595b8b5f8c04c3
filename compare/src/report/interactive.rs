//! Interactive plots of the HTML reports: zoomable, cursor-linked traces drawn in the browser
//! by the vendored uPlot (`vendor/`), from data embedded in the page as base64 Float32 arrays.
//!
//! The page stays whole without JavaScript: the PNGs remain as the fallback, and the script
//! hides them only once it runs. Traces are decimated to screen resolution by keeping, per x
//! bucket, each series' smallest and largest sample, so a single-sample spike survives.

use base64::Engine;
use serde::Serialize;
use std::collections::BTreeMap;

/// uPlot, its stylesheet and the glue that draws `Figure`s.
const UPLOT_JS: &str = include_str!("vendor/uPlot.iife.min.js");
const UPLOT_CSS: &str = include_str!("vendor/uPlot.min.css");
const GLUE_JS: &str = include_str!("report.js");

/// x buckets per trace: about two per pixel of a wide screen.
pub const BUCKETS: usize = 2000;

/// The drawing a figure needs: linked time-series panels, or a plan view of the line.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
#[serde(rename_all = "snake_case")]
pub enum FigureKind {
    Series,
    Plan,
}

/// One x coordinate a figure can be shown against ("t": run time, "d": distance along the line).
#[derive(Clone, Debug, Serialize)]
pub struct XMode {
    pub key: String,
    pub label: String,
}

impl XMode {
    pub fn new(key: &str, label: &str) -> XMode {
        XMode {
            key: key.into(),
            label: label.into(),
        }
    }
}

/// A vertical marker (segment start) at a position per x mode.
#[derive(Clone, Debug, Serialize)]
pub struct Marker {
    pub label: String,
    pub at: BTreeMap<String, f64>,
}

/// A shaded x interval (the fit window) per x mode.
#[derive(Clone, Debug, Serialize)]
pub struct Span {
    pub label: String,
    pub from: BTreeMap<String, f64>,
    pub to: BTreeMap<String, f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Series {
    pub label: String,
    pub color: String,
    /// Index into the figure's array pool.
    pub data: usize,
    /// One sigma per point, drawn as error bars.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sigma: Option<usize>,
    /// Points only, no connecting line.
    pub points: bool,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct Panel {
    pub title: String,
    pub y_label: String,
    /// Pool index of the x array per x mode.
    pub x: BTreeMap<String, usize>,
    pub series: Vec<Series>,
    pub markers: Vec<Marker>,
    pub spans: Vec<Span>,
    /// Horizontal reference lines (the clearance).
    pub y_refs: Vec<(String, f64)>,
    /// Names for integer x positions (the runs of a campaign).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_names: Option<Vec<String>>,
}

/// One interactive figure: its panels share a zoom and a cursor.
#[derive(Clone, Debug, Serialize)]
pub struct Figure {
    pub key: String,
    pub title: String,
    pub kind: FigureKind,
    pub x_modes: Vec<XMode>,
    pub panels: Vec<Panel>,
    /// x modes computed in the page from another: mode -> (source mode, pool index of the
    /// map's source values, of its target values), interpolated linearly (the map ascending).
    /// A panel then stores only the source x (distance from time: a quarter of the data).
    pub x_derived: BTreeMap<String, (String, usize, usize)>,
    /// base64 little-endian Float32 arrays, shared by reference (NaN: no value).
    pub arrays: Vec<String>,
    /// Keys of the PNGs this figure stands in for once the script runs (they stay the
    /// fallback without JavaScript).
    #[serde(skip)]
    pub replaces: Vec<String>,
    #[serde(skip)]
    pool: BTreeMap<String, usize>,
}

impl Figure {
    pub fn new(key: &str, title: &str, kind: FigureKind, x_modes: Vec<XMode>) -> Figure {
        Figure {
            key: key.into(),
            title: title.into(),
            kind,
            x_modes,
            panels: Vec::new(),
            x_derived: BTreeMap::new(),
            arrays: Vec::new(),
            replaces: Vec::new(),
            pool: BTreeMap::new(),
        }
    }

    /// Stores `values` as Float32 once; an identical array (a shared time axis) is reused.
    pub fn array(&mut self, values: impl IntoIterator<Item = f64>) -> usize {
        let encoded = encode_f32(values);
        if let Some(&k) = self.pool.get(&encoded) {
            return k;
        }
        self.arrays.push(encoded.clone());
        self.pool.insert(encoded, self.arrays.len() - 1);
        self.arrays.len() - 1
    }

    /// Bytes the figure's arrays take in the page.
    pub fn encoded_len(&self) -> usize {
        self.arrays.iter().map(String::len).sum()
    }
}

/// Values as base64 of little-endian f32; non-finite values become NaN (a gap in the trace).
pub fn encode_f32(values: impl IntoIterator<Item = f64>) -> String {
    let mut bytes = Vec::new();
    for v in values {
        let f = if v.is_finite() { v as f32 } else { f32::NAN };
        bytes.extend_from_slice(&f.to_le_bytes());
    }
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

/// The samples to keep of traces that share `x` (ascending): per bucket of the x range, the
/// first and last sample and each series' smallest and largest, in order. Everything when
/// there are no more samples than two per bucket.
pub fn envelope_indices(x: &[f64], series: &[&[f64]], buckets: usize) -> Vec<usize> {
    let n = x.len();
    if n <= 2 * buckets.max(1) {
        return (0..n).collect();
    }
    let (x0, x1) = (x[0], x[n - 1]);
    let width = (x1 - x0) / buckets as f64;
    if !(width > 0.0) {
        return (0..n).collect();
    }
    let mut keep = Vec::new();
    let mut start = 0;
    while start < n {
        let b = (((x[start] - x0) / width) as usize).min(buckets - 1);
        let mut end = start + 1;
        while end < n && (((x[end] - x0) / width) as usize).min(buckets - 1) == b {
            end += 1;
        }
        let mut chosen = vec![start, end - 1];
        for s in series {
            let (mut lo, mut hi) = (None::<usize>, None::<usize>);
            for i in start..end {
                let v = s[i];
                if !v.is_finite() {
                    continue;
                }
                if lo.is_none_or(|k| v < s[k]) {
                    lo = Some(i);
                }
                if hi.is_none_or(|k| v > s[k]) {
                    hi = Some(i);
                }
            }
            chosen.extend(lo);
            chosen.extend(hi);
            // A gap (NaN) in the bucket stays a gap.
            if let Some(i) = (start..end).find(|&i| !s[i].is_finite()) {
                chosen.push(i);
            }
        }
        chosen.sort_unstable();
        chosen.dedup();
        keep.extend(chosen);
        start = end;
    }
    keep
}

/// Curves with their own x (each ascending) on one common x grid for a shared plot: two grid
/// points per bucket, each curve's smallest and largest value in the bucket placed on them in
/// the order they occur; NaN where a curve has no sample in a bucket.
pub fn common_grid(curves: &[&[(f64, f64)]], buckets: usize) -> (Vec<f64>, Vec<Vec<f64>>) {
    let xs = curves.iter().flat_map(|c| c.iter().map(|p| p.0));
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    if !(x1 > x0) || buckets == 0 {
        let x: Vec<f64> = if x0.is_finite() { vec![x0] } else { vec![] };
        let ys = curves
            .iter()
            .map(|c| {
                x.iter()
                    .map(|_| c.first().map_or(f64::NAN, |p| p.1))
                    .collect()
            })
            .collect();
        return (x, ys);
    }
    let width = (x1 - x0) / buckets as f64;
    let grid: Vec<f64> = (0..buckets)
        .flat_map(|b| {
            let lo = x0 + b as f64 * width;
            [lo + 0.25 * width, lo + 0.75 * width]
        })
        .collect();
    let ys = curves
        .iter()
        .map(|c| {
            let mut y = vec![f64::NAN; 2 * buckets];
            // (index of min, index of max) per bucket
            let mut ext: Vec<Option<(usize, usize)>> = vec![None; buckets];
            for (i, &(x, v)) in c.iter().enumerate() {
                if !v.is_finite() {
                    continue;
                }
                let b = (((x - x0) / width) as usize).min(buckets - 1);
                ext[b] = Some(match ext[b] {
                    None => (i, i),
                    Some((lo, hi)) => (
                        if v < c[lo].1 { i } else { lo },
                        if v > c[hi].1 { i } else { hi },
                    ),
                });
            }
            for (b, e) in ext.iter().enumerate() {
                if let Some((lo, hi)) = *e {
                    let (first, second) = if lo <= hi { (lo, hi) } else { (hi, lo) };
                    y[2 * b] = c[first].1;
                    y[2 * b + 1] = c[second].1;
                }
            }
            y
        })
        .collect();
    (grid, ys)
}

/// `text` as a JSON document safe inside a `<script>` element.
fn script_safe_json(value: &impl Serialize) -> String {
    serde_json::to_string(value)
        .expect("figures serialise")
        .replace('<', "\\u003c")
        .replace('>', "\\u003e")
        .replace('&', "\\u0026")
}

/// What goes in `<head>`: uPlot's stylesheet and the report's, and the class that tells the
/// stylesheet JavaScript runs (set before the body is drawn, so fallbacks never flash).
pub fn head() -> String {
    format!(
        "<style>{UPLOT_CSS}\n.iplot{{margin:1em 0}}.iplot .uplot{{margin:0 0 4px}}.js .fallback{{display:none}}.no-js .iplot,.no-js .xmode{{display:none}}\
.xmode{{position:sticky;top:0;background:#fff;padding:4px 0;z-index:5;border-bottom:1px solid #eee}}.plan{{border:1px solid #eee}}</style>\n\
<script>document.documentElement.className=document.documentElement.className.replace('no-js','js');</script>\n"
    )
}

/// Where a figure is drawn.
pub fn placeholder(key: &str) -> String {
    format!(
        "<div class=\"iplot\" data-figure=\"{}\"></div>\n",
        super::escape_markup(key)
    )
}

/// The time/distance switch, shown where some figure has both.
pub fn x_mode_switch() -> String {
    "<div class=\"xmode\">x axis: <label><input type=\"radio\" name=\"xmode\" value=\"t\" checked> time</label> \
<label><input type=\"radio\" name=\"xmode\" value=\"d\"> distance along the line</label> \
<span class=\"hint\">(drag to zoom, double-click to reset; panels of one figure zoom together)</span></div>\n"
        .into()
}

/// The end of `<body>`: the figures' data, uPlot and the glue.
pub fn scripts(figures: &[Figure]) -> String {
    format!(
        "<script type=\"application/json\" id=\"guidance-figures\">{}</script>\n<script>{UPLOT_JS}</script>\n<script>{GLUE_JS}</script>\n",
        script_safe_json(&figures)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(s: &str) -> Vec<f32> {
        let b = base64::engine::general_purpose::STANDARD.decode(s).unwrap();
        b.chunks(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }

    #[test]
    fn float32_encoding_round_trips_and_marks_gaps() {
        let d = decode(&encode_f32([1.5, -2.25, f64::NAN, f64::INFINITY, 3600.001]));
        assert_eq!(d[0], 1.5);
        assert_eq!(d[1], -2.25);
        assert!(d[2].is_nan() && d[3].is_nan());
        assert!((d[4] - 3600.001).abs() < 5e-4);
        // "AADAPw==" is 1.5f32 little-endian (0x3fc00000), by hand.
        assert_eq!(encode_f32([1.5]), "AADAPw==");
    }

    #[test]
    fn envelope_keeps_a_single_sample_spike_and_every_bucket_extreme() {
        // 100,000 samples of a slow sine with one spike up and one down, 2,000 buckets.
        let n = 100_000;
        let x: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
        let mut y: Vec<f64> = x.iter().map(|t| (t * 0.1).sin()).collect();
        y[31_337] = 40.0;
        y[77_001] = -40.0;
        let model: Vec<f64> = x.iter().map(|t| (t * 0.1).cos()).collect();
        let keep = envelope_indices(&x, &[&y, &model], 2000);
        assert!(keep.contains(&31_337) && keep.contains(&77_001));
        assert!(
            keep.windows(2).all(|w| w[0] < w[1]),
            "ascending, no repeats"
        );
        assert!(keep.len() <= 2000 * 6, "{} kept", keep.len());
        assert!(keep.len() >= 2000 * 2);
        // Every series' global extremes survive, and so do the ends.
        assert_eq!(keep[0], 0);
        assert_eq!(*keep.last().unwrap(), n - 1);
        let kept_max = keep.iter().map(|&i| model[i]).fold(f64::MIN, f64::max);
        let true_max = model.iter().copied().fold(f64::MIN, f64::max);
        assert_eq!(kept_max, true_max);
    }

    #[test]
    fn short_traces_are_kept_whole() {
        let x: Vec<f64> = (0..100).map(f64::from).collect();
        assert_eq!(
            envelope_indices(&x, &[&x], 2000),
            (0..100).collect::<Vec<_>>()
        );
    }

    #[test]
    fn common_grid_keeps_each_curves_minimum_where_it_occurs() {
        // Two curves over 0..1000 m with their own sampling; the second dips to 1.2 at 612.3 m.
        let a: Vec<(f64, f64)> = (0..=1000).map(|i| (i as f64, 5.0)).collect();
        let b: Vec<(f64, f64)> = (0..=3000)
            .map(|i| {
                let s = i as f64 / 3.0;
                (s, if (s - 612.3).abs() < 0.2 { 1.2 } else { 4.0 })
            })
            .collect();
        let (x, ys) = common_grid(&[&a, &b], 100);
        assert_eq!(x.len(), 200);
        assert_eq!(ys[1].iter().copied().fold(f64::MAX, f64::min), 1.2);
        let k = ys[1].iter().position(|&v| v == 1.2).unwrap();
        assert!(
            (x[k] - 612.3).abs() <= 10.0,
            "bucket width 10 m: at {}",
            x[k]
        );
        assert!(ys[0].iter().all(|&v| v == 5.0));
    }

    #[test]
    fn figure_data_cannot_close_its_script_element() {
        let mut f = Figure::new("k", "</script><b>", FigureKind::Series, vec![]);
        f.array([1.0]);
        let s = scripts(&[f]);
        let data = s.split("</script>").next().unwrap();
        assert!(!data.contains("<b>"), "{data}");
        assert!(data.contains("\\u003c/script\\u003e"));
    }

    #[test]
    fn identical_arrays_are_stored_once() {
        let mut f = Figure::new("k", "t", FigureKind::Series, vec![]);
        let a = f.array([1.0, 2.0]);
        let b = f.array([1.0, 2.0]);
        let c = f.array([1.0, 3.0]);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(f.arrays.len(), 2);
    }

    #[test]
    fn vendored_uplot_is_the_documented_version_with_its_license() {
        assert!(UPLOT_JS.starts_with("/*! https://github.com/leeoniya/uPlot (v1.6.32) */"));
        let license = include_str!("vendor/LICENSE-uPlot");
        assert!(license.contains("MIT"));
        assert!(include_str!("vendor/README.md").contains("1.6.32"));
    }
}
