//! Line geometry (paper II.E, fig. 8-9): straight, clothoid transition, circular arc, as
//! functions of arc length s: curvature kappa, its derivative, heading psi, cant theta, and the
//! centre line's x, y in the inertial frame.
//!
//! Curvature and cant are piecewise linear in s (a clothoid is exactly that), so kappa and psi
//! are closed-form; x, y come from a table integrated once (Gauss-Legendre per cell) and
//! interpolated with cubic Hermite on (x, y, psi), which is exact to ~1e-10 m here.

use guidance_input::FileError;
use serde::Deserialize;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum LineError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error("{path}: segment {index} ({name}): {message}")]
    Segment {
        path: String,
        index: usize,
        name: String,
        message: String,
    },
}

/// What a segment's curvature and cant do along it.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum SegmentKind {
    /// Zero curvature; the cant as at the end.
    Straight,
    /// Clothoid: curvature and cant linear from the previous segment's end values to this
    /// one's.
    Transition,
    /// Constant curvature and cant.
    Arc,
}

impl SegmentKind {
    pub fn as_str(self) -> &'static str {
        match self {
            SegmentKind::Straight => "straight",
            SegmentKind::Transition => "transition",
            SegmentKind::Arc => "arc",
        }
    }
}

impl std::fmt::Display for SegmentKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for SegmentKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "straight" => Ok(SegmentKind::Straight),
            "transition" => Ok(SegmentKind::Transition),
            "arc" => Ok(SegmentKind::Arc),
            other => Err(format!(
                "kind \"{other}\" is not straight, transition or arc"
            )),
        }
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SegmentSpec {
    pub name: String,
    pub kind: SegmentKind,
    pub length_m: f64,
    /// Curvature at the segment's end, 1/m (positive: curving left). Arcs: 1/radius.
    #[serde(default)]
    pub curvature_end_per_m: Option<f64>,
    #[serde(default)]
    pub radius_m: Option<f64>,
    /// Cant (cross slope) at the end, rad; positive lowers the inside (left for a left curve).
    #[serde(default)]
    pub cant_end_rad: Option<f64>,
    #[serde(default)]
    pub cant_end_deg: Option<f64>,
}

#[derive(Clone, Debug, Deserialize)]
struct LineFile {
    name: String,
    #[serde(default)]
    source: Option<String>,
    segments: Vec<SegmentSpec>,
}

/// One segment with linear curvature and cant over `[s0, s0 + length]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    pub name: String,
    pub kind: SegmentKind,
    pub s0: f64,
    pub length: f64,
    pub kappa0: f64,
    pub kappa1: f64,
    pub theta0: f64,
    pub theta1: f64,
    pub psi0: f64,
    /// Curvature and cant rates (constant over the segment), kept rather than divided out on
    /// every lookup.
    pub dkappa_ds: f64,
    pub dtheta_ds: f64,
}

/// The line's state at one arc position.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackPoint {
    pub s: f64,
    pub x: f64,
    pub y: f64,
    pub psi: f64,
    pub kappa: f64,
    pub dkappa_ds: f64,
    pub theta: f64,
    pub dtheta_ds: f64,
    /// cos and sin of `psi`, computed once (the hot path needs them for every point).
    pub cos_psi: f64,
    pub sin_psi: f64,
}

impl TrackPoint {
    /// Unit tangent and left normal in the inertial frame.
    #[inline]
    pub fn tangent(&self) -> [f64; 2] {
        [self.cos_psi, self.sin_psi]
    }
    #[inline]
    pub fn normal(&self) -> [f64; 2] {
        [-self.sin_psi, self.cos_psi]
    }
}

#[derive(Clone, Debug)]
pub struct Line {
    pub name: String,
    pub source: Option<String>,
    pub segments: Vec<Segment>,
    /// x, y, cos psi, sin psi at s = k * TABLE_STEP.
    table: Vec<[f64; 4]>,
    /// psi at the same nodes, so `at` turns the node's cos/sin into its own by a small rotation.
    table_psi: Vec<f64>,
}

const TABLE_STEP: f64 = 0.5;

impl Line {
    pub fn load(path: &Path) -> Result<Line, LineError> {
        let p = path.display().to_string();
        let text = guidance_input::read_text(path)?;
        Line::parse(&text, &p)
    }

    /// A line file's text; `path` names it in errors.
    pub fn parse(text: &str, path: &str) -> Result<Line, LineError> {
        let p = path.to_string();
        let file: LineFile = guidance_input::parse_toml(text, &p)?;
        let mut line = Line::from_segments(&file.name, &file.segments, &p)?;
        line.source = file.source;
        Ok(line)
    }

    pub fn from_segments(name: &str, specs: &[SegmentSpec], path: &str) -> Result<Line, LineError> {
        if specs.is_empty() {
            return Err(LineError::File(FileError::Invalid {
                path: path.into(),
                message: "a line needs at least one segment".into(),
            }));
        }
        let mut segments: Vec<Segment> = Vec::new();
        let (mut s, mut kappa, mut theta, mut psi) = (0.0, 0.0, 0.0, 0.0);
        for (index, sp) in specs.iter().enumerate() {
            let err = |message: String| LineError::Segment {
                path: path.into(),
                index: index + 1,
                name: sp.name.clone(),
                message,
            };
            if !(sp.length_m.is_finite() && sp.length_m > 0.0) {
                return Err(err(format!(
                    "length_m must be positive, got {}",
                    sp.length_m
                )));
            }
            let theta_end = match (sp.cant_end_rad, sp.cant_end_deg) {
                (Some(r), None) => r,
                (None, Some(d)) => d.to_radians(),
                (None, None) => theta,
                (Some(_), Some(_)) => {
                    return Err(err("give cant_end_rad or cant_end_deg, not both".into()))
                }
            };
            let kappa_end = match (sp.curvature_end_per_m, sp.radius_m) {
                (Some(k), None) => k,
                (None, Some(r)) if r != 0.0 => 1.0 / r,
                (None, None) => kappa,
                _ => {
                    return Err(err(
                        "give curvature_end_per_m or a non-zero radius_m, not both".into(),
                    ))
                }
            };
            let (k0, k1, t0, t1) = match sp.kind {
                SegmentKind::Straight => {
                    if kappa_end != 0.0
                        || (sp.curvature_end_per_m.is_none()
                            && sp.radius_m.is_none()
                            && kappa != 0.0)
                    {
                        return Err(err(
                            "a straight follows zero curvature; put a transition before it".into(),
                        ));
                    }
                    (0.0, 0.0, theta_end, theta_end)
                }
                SegmentKind::Arc => {
                    if (kappa_end - kappa).abs() > 1e-12 || (theta_end - theta).abs() > 1e-12 {
                        if segments.is_empty() {
                            (kappa_end, kappa_end, theta_end, theta_end)
                        } else {
                            return Err(err(format!("an arc keeps curvature and cant constant; the previous segment ends at curvature {kappa} and cant {theta}, use a transition")));
                        }
                    } else {
                        (kappa_end, kappa_end, theta_end, theta_end)
                    }
                }
                SegmentKind::Transition => (kappa, kappa_end, theta, theta_end),
            };
            if !(k1.is_finite() && t1.is_finite() && t1.abs() < 0.3) {
                return Err(err(
                    "curvature and cant must be finite, cant below 0.3 rad".into()
                ));
            }
            segments.push(Segment {
                name: sp.name.clone(),
                kind: sp.kind,
                s0: s,
                length: sp.length_m,
                kappa0: k0,
                kappa1: k1,
                theta0: t0,
                theta1: t1,
                psi0: psi,
                dkappa_ds: (k1 - k0) / sp.length_m,
                dtheta_ds: (t1 - t0) / sp.length_m,
            });
            psi += sp.length_m * (k0 + k1) / 2.0;
            s += sp.length_m;
            kappa = k1;
            theta = t1;
        }
        let mut line = Line {
            name: name.to_string(),
            source: None,
            segments,
            table: Vec::new(),
            table_psi: Vec::new(),
        };
        line.build_table();
        Ok(line)
    }

    pub fn length(&self) -> f64 {
        let last = self.segments.last().expect("a line has segments");
        last.s0 + last.length
    }

    fn segment_at(&self, s: f64) -> &Segment {
        let i = self
            .segments
            .partition_point(|seg| seg.s0 <= s)
            .saturating_sub(1);
        &self.segments[i]
    }

    /// Curvature, its derivative, heading, cant and cant rate at `s` (clamped to the line).
    #[inline(always)]
    fn local(&self, s: f64) -> (f64, f64, f64, f64, f64) {
        let seg = self.segment_at(s);
        let u = (s - seg.s0).clamp(0.0, seg.length);
        let (dk, dt) = (seg.dkappa_ds, seg.dtheta_ds);
        let kappa = seg.kappa0 + dk * u;
        let psi = seg.psi0 + seg.kappa0 * u + 0.5 * dk * u * u;
        (kappa, dk, psi, seg.theta0 + dt * u, dt)
    }

    pub fn heading(&self, s: f64) -> f64 {
        self.local(s).2
    }

    fn build_table(&mut self) {
        // 5-point Gauss-Legendre per cell on (cos psi, sin psi): psi is at most quadratic in s
        // within a segment, so each cell is integrated to round-off; cells straddling a joint
        // are split there.
        const GX: [f64; 5] = [
            -0.906_179_845_938_664,
            -0.538_469_310_105_683,
            0.0,
            0.538_469_310_105_683,
            0.906_179_845_938_664,
        ];
        const GW: [f64; 5] = [
            0.236_926_885_056_189,
            0.478_628_670_499_366,
            0.568_888_888_888_889,
            0.478_628_670_499_366,
            0.236_926_885_056_189,
        ];
        let n = (self.length() / TABLE_STEP).ceil() as usize + 1;
        let mut table = Vec::with_capacity(n + 1);
        let mut table_psi = Vec::with_capacity(n + 1);
        let (mut x, mut y) = (0.0f64, 0.0f64);
        let psi0 = self.local(0.0).2;
        table.push([x, y, psi0.cos(), psi0.sin()]);
        table_psi.push(psi0);
        let joints: Vec<f64> = self.segments.iter().map(|s| s.s0).collect();
        for k in 0..n {
            let (a, b) = (k as f64 * TABLE_STEP, (k + 1) as f64 * TABLE_STEP);
            let mut cuts = vec![a];
            cuts.extend(joints.iter().copied().filter(|&j| j > a && j < b));
            cuts.push(b);
            for w in cuts.windows(2) {
                let (lo, hi) = (w[0], w[1]);
                let (mid, half) = ((lo + hi) / 2.0, (hi - lo) / 2.0);
                for (gx, gw) in GX.iter().zip(GW) {
                    let psi = self.heading_unclamped(mid + half * gx, lo);
                    x += half * gw * psi.cos();
                    y += half * gw * psi.sin();
                }
            }
            let psi = self.local((b).min(self.length())).2;
            table.push([x, y, psi.cos(), psi.sin()]);
            table_psi.push(psi);
        }
        self.table = table;
        self.table_psi = table_psi;
    }

    /// Heading in the segment that contains `anchor`, extrapolated past the line's end.
    fn heading_unclamped(&self, s: f64, anchor: f64) -> f64 {
        let seg = self.segment_at(anchor);
        let u = s - seg.s0;
        let dk = seg.dkappa_ds;
        if u > seg.length {
            let end = seg.psi0 + seg.kappa0 * seg.length + 0.5 * dk * seg.length * seg.length;
            return end + seg.kappa1 * (u - seg.length);
        }
        seg.psi0 + seg.kappa0 * u + 0.5 * dk * u * u
    }

    /// The full track state at `s`; positions beyond the ends extend the end tangents.
    /// Always inlined: the right-hand side's AVX2 build then compiles it too.
    #[inline(always)]
    pub fn at(&self, s: f64) -> TrackPoint {
        let (kappa, dkappa_ds, psi, theta, dtheta_ds) = self.local(s);
        let len = self.length();
        let sc = s.clamp(0.0, len);
        let k = ((sc / TABLE_STEP) as usize).min(self.table.len() - 2);
        let (pa, pb) = (self.table[k], self.table[k + 1]);
        let h = TABLE_STEP;
        let t = (sc - k as f64 * TABLE_STEP) / h;
        let (h00, h10, h01, h11) = (
            2.0 * t * t * t - 3.0 * t * t + 1.0,
            t * t * t - 2.0 * t * t + t,
            -2.0 * t * t * t + 3.0 * t * t,
            t * t * t - t * t,
        );
        // Cubic Hermite on position with the tabled unit tangents (cos, sin of psi).
        let mut x = h00 * pa[0] + h10 * h * pa[2] + h01 * pb[0] + h11 * h * pb[2];
        let mut y = h00 * pa[1] + h10 * h * pa[3] + h01 * pb[1] + h11 * h * pb[3];
        let (sin_psi, cos_psi) = rotate(pa[3], pa[2], psi - self.table_psi[k]);
        let extra = s - sc;
        let dkappa_ds = if extra != 0.0 {
            x += extra * cos_psi;
            y += extra * sin_psi;
            0.0
        } else {
            dkappa_ds
        };
        TrackPoint {
            s,
            x,
            y,
            psi,
            kappa,
            dkappa_ds,
            theta,
            dtheta_ds,
            cos_psi,
            sin_psi,
        }
    }

    /// Mirror image (curving the other way, cant mirrored with it).
    pub fn mirrored(&self) -> Line {
        let specs: Vec<SegmentSpec> = self
            .segments
            .iter()
            .map(|s| SegmentSpec {
                name: s.name.clone(),
                kind: s.kind,
                length_m: s.length,
                curvature_end_per_m: Some(-s.kappa1),
                radius_m: None,
                cant_end_rad: Some(-s.theta1),
                cant_end_deg: None,
            })
            .collect();
        let mut m = Line::from_segments(&self.name, &specs, "mirrored")
            .expect("a mirrored valid line is valid");
        m.source = self.source.clone();
        m
    }
}

/// (sin, cos) of a + d from (sin a, cos a), for the small d of the rail and body angles: Taylor
/// terms to d^7 are exact to rounding below 0.05 rad and far cheaper than `sin_cos` in the
/// model's inner loop; larger d falls back to it.
#[inline]
pub fn rotate(sin_a: f64, cos_a: f64, d: f64) -> (f64, f64) {
    if d.abs() > 0.05 {
        let (sd, cd) = d.sin_cos();
        return (sin_a * cd + cos_a * sd, cos_a * cd - sin_a * sd);
    }
    // Reciprocal constants: a float division by 6.0 stays a division (~15 cycles, 45 calls a
    // right-hand side); the products differ from it by an ulp of terms below 4e-4.
    let d2 = d * d;
    let sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0))));
    let cd = 1.0
        - d2 * 0.5
            * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0))));
    (sin_a * cd + cos_a * sd, cos_a * cd - sin_a * sd)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_matches_sin_cos() {
        for a in [-2.0f64, 0.0, 0.3, 1.7] {
            for d in [-0.3, -0.049, -1e-3, 0.0, 2e-4, 0.01, 0.0499, 0.2] {
                let (s, c) = rotate(a.sin(), a.cos(), d);
                assert!(
                    (s - (a + d).sin()).abs() < 4e-16 && (c - (a + d).cos()).abs() < 4e-16,
                    "{a} {d}"
                );
            }
        }
    }

    fn curve() -> Line {
        let seg =
            |name: &str, kind: &str, len: f64, k: Option<f64>, cant: Option<f64>| SegmentSpec {
                name: name.into(),
                kind: kind.parse().unwrap(),
                length_m: len,
                curvature_end_per_m: k,
                radius_m: None,
                cant_end_rad: cant,
                cant_end_deg: None,
            };
        Line::from_segments(
            "test",
            &[
                seg("L1", "straight", 100.0, None, None),
                seg("T1", "transition", 150.0, Some(1.0 / 300.0), Some(0.004)),
                seg("C", "arc", 300.0, Some(1.0 / 300.0), Some(0.004)),
                seg("T2", "transition", 150.0, Some(0.0), Some(0.0)),
                seg("L2", "straight", 100.0, None, None),
            ],
            "t",
        )
        .unwrap()
    }

    #[test]
    fn heading_change_is_the_integral_of_curvature() {
        let l = curve();
        // integral: 150 * k/2 + 300 * k + 150 * k/2 = 450 k
        assert!((l.heading(800.0) - 450.0 / 300.0).abs() < 1e-12);
        // trapezoid over a fine grid of kappa(s) agrees with psi(s) everywhere
        let mut psi = 0.0;
        let ds = 0.01;
        for i in 0..80000 {
            let s = i as f64 * ds;
            psi += ds * (l.at(s).kappa + l.at(s + ds).kappa) / 2.0;
            if i % 5000 == 0 {
                assert!((psi - l.at(s + ds).psi).abs() < 1e-9, "s={s}");
            }
        }
    }

    #[test]
    fn arc_radius_from_xy_is_the_radius() {
        let l = curve();
        // three points on the arc: circumradius
        let p: Vec<[f64; 2]> = [300.0, 400.0, 500.0]
            .iter()
            .map(|&s| {
                let t = l.at(s);
                [t.x, t.y]
            })
            .collect();
        let d = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        let (a, b, c) = (d(p[0], p[1]), d(p[1], p[2]), d(p[0], p[2]));
        let area = ((p[1][0] - p[0][0]) * (p[2][1] - p[0][1])
            - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]))
            .abs()
            / 2.0;
        let r = a * b * c / (4.0 * area);
        assert!((r - 300.0).abs() < 1e-6, "radius {r}");
    }

    #[test]
    fn continuous_at_joints_and_tangent_matches_heading() {
        let l = curve();
        for seg in &l.segments[1..] {
            let (a, b) = (l.at(seg.s0 - 1e-7), l.at(seg.s0 + 1e-7));
            assert!(
                (a.x - b.x).abs() < 1e-6
                    && (a.y - b.y).abs() < 1e-6
                    && (a.psi - b.psi).abs() < 1e-9,
                "{}",
                seg.name
            );
            assert!(
                (a.kappa - b.kappa).abs() < 1e-8 && (a.theta - b.theta).abs() < 1e-8,
                "{}",
                seg.name
            );
        }
        // d(x,y)/ds = (cos psi, sin psi) by central differences, and |dP/ds| = 1
        for s in [50.0, 175.0, 400.0, 620.0, 790.0] {
            let (a, b) = (l.at(s - 1e-3), l.at(s + 1e-3));
            let (dx, dy) = ((b.x - a.x) / 2e-3, (b.y - a.y) / 2e-3);
            let psi = l.at(s).psi;
            assert!(
                (dx - psi.cos()).abs() < 1e-6 && (dy - psi.sin()).abs() < 1e-6,
                "s={s}"
            );
        }
    }

    #[test]
    fn mirrored_line_mirrors_y_and_heading() {
        let l = curve();
        let m = l.mirrored();
        for s in [0.0, 200.0, 450.0, 800.0] {
            let (a, b) = (l.at(s), m.at(s));
            assert!(
                (a.x - b.x).abs() < 1e-9
                    && (a.y + b.y).abs() < 1e-9
                    && (a.psi + b.psi).abs() < 1e-12
                    && (a.theta + b.theta).abs() < 1e-15
            );
        }
    }

    #[test]
    fn bad_segments_are_named() {
        let text = "name = \"b\"\n[[segments]]\nname = \"X\"\nkind = \"spiral\"\nlength_m = 10.0\n";
        let e = Line::parse(text, "b.toml").unwrap_err().to_string();
        assert!(
            e.contains("b.toml") && e.contains("line 4") && e.contains("spiral"),
            "{e}"
        );
        assert!(
            e.contains("straight") && e.contains("transition") && e.contains("arc"),
            "{e}"
        );
        let bad = [SegmentSpec {
            name: "X".into(),
            kind: SegmentKind::Straight,
            length_m: 10.0,
            curvature_end_per_m: Some(0.01),
            radius_m: None,
            cant_end_rad: None,
            cant_end_deg: None,
        }];
        let e = Line::from_segments("b", &bad, "b.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("b.toml: segment 1 (X)") && e.contains("straight"),
            "{e}"
        );
    }
}
