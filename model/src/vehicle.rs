//! Vehicle topology and parameters as data (`data/vehicle/*.toml`): which bodies ride on which
//! track frame, which magnet end hangs on which bogie, where the pendulums are, and every
//! parameter with its unit and source. Another vehicle is another file.

use guidance_input::FileError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error("--set {key}: {message}")]
    Set { key: String, message: String },
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Param {
    pub value: f64,
    pub unit: String,
    pub source: String,
    /// The prior's one standard deviation as a share of `value` (see [`Param::prior_sigma`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_rel: Option<f64>,
    /// The prior's one standard deviation in the parameter's unit, where a share of the value
    /// makes no sense (a value about 0). At most one of `sigma` and `sigma_rel`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
    #[serde(default)]
    pub note: String,
}

/// The prior's relative width by source where the file names none: `paper` 2 %, `sourced`
/// 10 %, `estimated` 30 %.
pub fn default_sigma_rel(source: &str) -> f64 {
    match source {
        "paper" => 0.02,
        "sourced" => 0.1,
        _ => 0.3,
    }
}

impl Param {
    /// One standard deviation of the parameter's Gaussian prior, centred on `value`: `sigma`,
    /// else `sigma_rel` (or the source's default, [`default_sigma_rel`]) times |value|.
    /// `None` (a flat prior) for a value of 0 with no absolute `sigma`.
    pub fn prior_sigma(&self) -> Option<f64> {
        if let Some(s) = self.sigma {
            return Some(s);
        }
        let rel = self
            .sigma_rel
            .unwrap_or_else(|| default_sigma_rel(&self.source));
        let s = rel * self.value.abs();
        (s > 0.0).then_some(s)
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MagnetEndsToml {
    front: String,
    back: String,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PendulumToml {
    position: u32,
    bogie: String,
    end: String,
    spring: String,
    load_denominator: f64,
}

/// Where each guidance magnet sits against its rail, and so which way it pulls.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Arrangement {
    /// Transrapid/TR08: the rails are the side faces of the guideway beam and each magnet sits
    /// outboard of its rail, so it attracts the vehicle inward, toward the beam (the left
    /// magnet pulls right). A magnet moving outward opens its gap.
    MagnetsOutboard,
    /// The mirror: rails outboard of the magnets, each magnet pulls outward (the left magnet
    /// pulls left). A magnet moving outward closes its gap.
    MagnetsInboard,
}

impl Arrangement {
    /// The direction of a magnet's attraction on the vehicle along the track frame's left
    /// normal (+1 left, -1 right), for a magnet on `side`. The gap closes as the magnet moves
    /// this way.
    pub fn pull(self, side: Side) -> f64 {
        match self {
            Arrangement::MagnetsOutboard => -side.sign(),
            Arrangement::MagnetsInboard => side.sign(),
        }
    }
}

/// Which side of the vehicle, looking forward.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// +1 left, -1 right: the sign along the track frame's left normal.
    pub fn sign(self) -> f64 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }
}

/// A unit's gap-sensor installation offset as a parameter key: `sensor_offset_mm.UNIT`, the
/// one key family the vehicle file does not list (one per unit, 0 unless set).
pub fn sensor_offset_key(unit: &str) -> String {
    format!("{SENSOR_OFFSET_PREFIX}{unit}")
}

/// The unit a `sensor_offset_mm.UNIT` key names, or `None` for any other key.
pub fn sensor_offset_unit(key: &str) -> Option<&str> {
    key.strip_prefix(SENSOR_OFFSET_PREFIX)
}

const SENSOR_OFFSET_PREFIX: &str = "sensor_offset_mm.";

/// Which half of a magnet a control unit drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Half {
    Front,
    Back,
}

impl Half {
    /// +1 front, -1 back: the sign along the vehicle's x.
    pub fn sign(self) -> f64 {
        match self {
            Half::Front => 1.0,
            Half::Back => -1.0,
        }
    }

    /// 0 front, 1 back: the index into a magnet's `units` and end arrays.
    pub fn index(self) -> usize {
        match self {
            Half::Front => 0,
            Half::Back => 1,
        }
    }
}

/// How the secondary suspension's springs act between bogie and carriage (paper eq. 33-34).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SecondarySprings {
    /// As the paper writes it: `C_b` (pendulum stiffness plus the y-spring) along the
    /// deformation vector r12, so the y-spring also resists longitudinal motion.
    #[default]
    AlongRod,
    /// The pendulum's gravity stiffness along r12 (it acts both ways), the y-spring along y
    /// only, and `secondary_longitudinal_n_per_m` along x (the x-direction rods).
    ByAxis,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TopologyToml {
    /// `magnets_outboard` (TR08) or `magnets_inboard`.
    arrangement: Arrangement,
    /// `along_rod` (the paper's eq. 33-34, the default) or `by_axis`.
    #[serde(default)]
    secondary_springs: SecondarySprings,
    frames: Vec<String>,
    carriage_frame: String,
    bogies: Vec<String>,
    magnets: Vec<String>,
    magnet_ends: BTreeMap<String, MagnetEndsToml>,
    pendulums: Vec<PendulumToml>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct VehicleToml {
    name: String,
    topology: TopologyToml,
    parameters: BTreeMap<String, Param>,
}

/// Typed parameters in SI units (angles in rad).
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    pub frame_spacing_m: f64,
    pub primary_cy_n_per_m: f64,
    pub primary_cw1_nm_per_rad: f64,
    pub primary_cw2_nm_per_rad: f64,
    pub chopper_limit_v: f64,
    pub limit_clearance_m: f64,
    pub nominal_gap_m: f64,
    pub gravity_mps2: f64,
    pub carriage_mass_kg: f64,
    pub carriage_inertia_kgm2: f64,
    pub bogie_mass_kg: f64,
    pub bogie_inertia_kgm2: f64,
    pub magnet_mass_kg: f64,
    pub magnet_inertia_kgm2: f64,
    pub magnet_length_m: f64,
    pub magnet_lateral_m: f64,
    pub primary_attach_x_m: f64,
    pub magnet_constant_nm2_per_a2: f64,
    pub coil_resistance_ohm: f64,
    pub bias_current_a: f64,
    pub pendulum_length_m: f64,
    pub pendulum_lateral_m: f64,
    pub aux_spring_n_per_m: f64,
    pub limit_spring_n_per_m: f64,
    pub secondary_damping_ns_per_m: f64,
    pub primary_damping_ns_per_m: f64,
    pub kp_v_per_m: f64,
    pub ki_v_per_ms: f64,
    pub kv_v_s_per_m: f64,
    pub kc_v_per_a: f64,
    pub load_split: f64,
    pub eddy_brake_yaw_nm_m: f64,
    /// Gap at which a magnet end's skid meets the rail (0: the face itself).
    pub skid_clearance_m: f64,
    pub contact_stiffness_n_per_m: f64,
    pub contact_damping_ns_per_m: f64,
    /// Coulomb friction of a rubbing magnet end on the rail.
    pub friction_mu: f64,
    /// The gap below which the iron saturates at the bias current: `i/delta` is capped at
    /// `i0 / saturation_gap_m`.
    pub saturation_gap_m: f64,
    /// Longitudinal stiffness per pendulum site in the `by_axis` secondary form, N/m.
    pub secondary_longitudinal_n_per_m: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BodyKind {
    Carriage,
    Bogie,
    Magnet,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Body {
    pub name: String,
    pub kind: BodyKind,
    /// Index of the track frame the body rides in.
    pub frame: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SecondarySpring {
    /// y-direction auxiliary spring, always acting.
    Aux,
    /// Limit spring beyond the clearance only.
    Limit,
}

/// One pendulum rod between a bogie and the carriage, on one side.
#[derive(Clone, Debug, PartialEq)]
pub struct PendulumSite {
    pub position: u32,
    pub bogie_body: usize,
    pub x_on_bogie_m: f64,
    pub x_on_carriage_m: f64,
    pub side: Side,
    pub spring: SecondarySpring,
    pub load_share: f64,
}

/// One primary device: a magnet end and the bogie point it hangs on.
#[derive(Clone, Debug, PartialEq)]
pub struct PrimarySite {
    pub magnet: usize,
    pub bogie_body: usize,
    pub x_on_magnet_m: f64,
    pub x_on_bogie_m: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Magnet {
    /// `t1-l`
    pub name: String,
    pub body: usize,
    /// Where the magnet sits.
    pub side: Side,
    /// +1 or -1: which way along the left normal its attraction acts on the vehicle, and the
    /// direction in which a displacement closes its gap ([`Arrangement::pull`]).
    pub pull: f64,
    /// Unit indices of the front and back half.
    pub units: [usize; 2],
}

#[derive(Clone, Debug, PartialEq)]
pub struct Unit {
    /// `t1-lf`
    pub name: String,
    pub magnet: usize,
    pub half: Half,
    /// The unit at the same position on the other side (differential control, eq. 35).
    pub partner: usize,
}

#[derive(Clone, Debug)]
pub struct Vehicle {
    pub name: String,
    pub params: Params,
    /// Every parameter as written, after overrides (for manifests).
    pub table: BTreeMap<String, Param>,
    pub frame_names: Vec<String>,
    /// Longitudinal position of each frame behind the front frame (0, -l_t, -2 l_t, …).
    pub frame_x_m: Vec<f64>,
    pub bodies: Vec<Body>,
    pub magnets: Vec<Magnet>,
    pub units: Vec<Unit>,
    pub primaries: Vec<PrimarySite>,
    pub pendulums: Vec<PendulumSite>,
    pub carriage: usize,
    pub arrangement: Arrangement,
    pub secondary_springs: SecondarySprings,
    /// Gap-sensor installation offset per unit (m): the sensor reads true gap + offset.
    pub sensor_offset_m: Vec<f64>,
    topo: TopologyToml,
}

fn take(map: &BTreeMap<String, Param>, key: &str, path: &str) -> Result<f64, VehicleError> {
    let p = map.get(key).ok_or_else(|| {
        VehicleError::File(FileError::Invalid {
            path: path.into(),
            message: match map
                .keys()
                .filter(|k| sensor_offset_unit(k).is_none())
                .min_by_key(|k| edit_distance(k, key))
                .filter(|k| edit_distance(k, key) <= 3)
            {
                Some(near) => {
                    format!("parameter {key} is missing ({near} is in the file: a typo?)")
                }
                None => format!("parameter {key} is missing"),
            },
        })
    })?;
    if !p.value.is_finite() {
        return Err(VehicleError::File(FileError::Invalid {
            path: path.into(),
            message: format!("parameter {key} is not finite"),
        }));
    }
    for (what, s) in [("sigma_rel", p.sigma_rel), ("sigma", p.sigma)] {
        if let Some(s) = s {
            if !(s.is_finite() && s > 0.0) {
                return Err(VehicleError::File(FileError::Invalid {
                    path: path.into(),
                    message: format!(
                        "parameter {key}: {what} must be positive and finite, got {s}"
                    ),
                }));
            }
        }
    }
    if p.sigma_rel.is_some() && p.sigma.is_some() {
        return Err(VehicleError::File(FileError::Invalid {
            path: path.into(),
            message: format!("parameter {key}: give sigma_rel or sigma, not both"),
        }));
    }
    if !matches!(p.source.as_str(), "paper" | "sourced" | "estimated") {
        return Err(VehicleError::File(FileError::Invalid {
            path: path.into(),
            message: format!(
                "parameter {key}: source must be paper, sourced or estimated, got \"{}\"",
                p.source
            ),
        }));
    }
    Ok(p.value)
}

impl Params {
    fn from_table(t: &BTreeMap<String, Param>, path: &str) -> Result<Params, VehicleError> {
        // Every key must be one the model reads: a mistyped parameter is never ignored.
        let known = std::cell::RefCell::new(Vec::<String>::new());
        let g = |k: &str| {
            known.borrow_mut().push(k.to_string());
            take(t, k, path)
        };
        let deg = std::f64::consts::PI / 180.0;
        let p = Params {
            frame_spacing_m: g("frame_spacing_m")?,
            primary_cy_n_per_m: g("primary_cy_n_per_m")?,
            primary_cw1_nm_per_rad: g("primary_cw1_nm_per_deg")? / deg,
            primary_cw2_nm_per_rad: g("primary_cw2_nm_per_deg")? / deg,
            chopper_limit_v: g("chopper_limit_v")?,
            limit_clearance_m: g("limit_spring_clearance_m")?,
            nominal_gap_m: g("nominal_gap_m")?,
            gravity_mps2: g("gravity_mps2")?,
            carriage_mass_kg: g("carriage_mass_kg")?,
            carriage_inertia_kgm2: g("carriage_inertia_kgm2")?,
            bogie_mass_kg: g("bogie_mass_kg")?,
            bogie_inertia_kgm2: g("bogie_inertia_kgm2")?,
            magnet_mass_kg: g("magnet_mass_kg")?,
            magnet_inertia_kgm2: g("magnet_inertia_kgm2")?,
            magnet_length_m: g("magnet_length_m")?,
            magnet_lateral_m: g("magnet_lateral_m")?,
            primary_attach_x_m: g("primary_attach_x_m")?,
            magnet_constant_nm2_per_a2: g("magnet_constant_nm2_per_a2")?,
            coil_resistance_ohm: g("coil_resistance_ohm")?,
            bias_current_a: g("bias_current_a")?,
            pendulum_length_m: g("pendulum_length_m")?,
            pendulum_lateral_m: g("pendulum_lateral_m")?,
            aux_spring_n_per_m: g("aux_spring_n_per_m")?,
            limit_spring_n_per_m: g("limit_spring_n_per_m")?,
            secondary_damping_ns_per_m: g("secondary_damping_ns_per_m")?,
            primary_damping_ns_per_m: g("primary_damping_ns_per_m")?,
            kp_v_per_m: g("kp_v_per_m")?,
            ki_v_per_ms: g("ki_v_per_ms")?,
            kv_v_s_per_m: g("kv_v_s_per_m")?,
            kc_v_per_a: g("kc_v_per_a")?,
            load_split: g("load_split")?,
            eddy_brake_yaw_nm_m: g("eddy_brake_yaw_nm_m")?,
            skid_clearance_m: g("skid_clearance_m")?,
            contact_stiffness_n_per_m: g("contact_stiffness_n_per_m")?,
            contact_damping_ns_per_m: g("contact_damping_ns_per_m")?,
            friction_mu: g("friction_coefficient")?,
            saturation_gap_m: g("saturation_gap_m")?,
            secondary_longitudinal_n_per_m: g("secondary_longitudinal_n_per_m")?,
        };
        let known = known.into_inner();
        if let Some(k) = t
            .keys()
            .find(|k| !known.contains(k) && sensor_offset_unit(k).is_none())
        {
            let near = known
                .iter()
                .min_by_key(|n| edit_distance(n, k))
                .cloned()
                .unwrap_or_default();
            return Err(VehicleError::File(FileError::Invalid {
                path: path.into(),
                message: format!("parameter {k} is not one the model reads (did you mean {near}?)"),
            }));
        }
        let positive = [
            ("frame_spacing_m", p.frame_spacing_m),
            ("nominal_gap_m", p.nominal_gap_m),
            ("carriage_mass_kg", p.carriage_mass_kg),
            ("carriage_inertia_kgm2", p.carriage_inertia_kgm2),
            ("bogie_mass_kg", p.bogie_mass_kg),
            ("bogie_inertia_kgm2", p.bogie_inertia_kgm2),
            ("magnet_mass_kg", p.magnet_mass_kg),
            ("magnet_inertia_kgm2", p.magnet_inertia_kgm2),
            ("magnet_length_m", p.magnet_length_m),
            ("magnet_constant_nm2_per_a2", p.magnet_constant_nm2_per_a2),
            ("coil_resistance_ohm", p.coil_resistance_ohm),
            ("bias_current_a", p.bias_current_a),
            ("pendulum_length_m", p.pendulum_length_m),
            ("chopper_limit_v", p.chopper_limit_v),
            ("contact_stiffness_n_per_m", p.contact_stiffness_n_per_m),
            ("saturation_gap_m", p.saturation_gap_m),
        ];
        for (k, v) in positive {
            if v <= 0.0 {
                return Err(VehicleError::File(FileError::Invalid {
                    path: path.into(),
                    message: format!("parameter {k} must be positive, got {v}"),
                }));
            }
        }
        if p.load_split.abs() >= 1.0 {
            return Err(VehicleError::File(FileError::Invalid {
                path: path.into(),
                message: format!("load_split must be within (-1, 1), got {}", p.load_split),
            }));
        }
        Ok(p)
    }
}

/// Levenshtein distance, for "did you mean" on a mistyped key.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != *cb))
                .min(row[j] + 1)
                .min(row[j + 1] + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

impl Vehicle {
    pub fn load(path: &Path) -> Result<Vehicle, VehicleError> {
        let p = path.display().to_string();
        let text = guidance_input::read_text(path)?;
        Vehicle::parse(&text, &p)
    }

    pub fn parse(text: &str, path: &str) -> Result<Vehicle, VehicleError> {
        let file: VehicleToml = guidance_input::parse_toml(text, path)?;
        Vehicle::build(file.name, file.topology, file.parameters, path)
    }

    fn build(
        name: String,
        topo: TopologyToml,
        table: BTreeMap<String, Param>,
        path: &str,
    ) -> Result<Vehicle, VehicleError> {
        let inv = |message: String| {
            VehicleError::File(FileError::Invalid {
                path: path.into(),
                message,
            })
        };
        let params = Params::from_table(&table, path)?;
        let frame = |n: &str| {
            topo.frames.iter().position(|f| f == n).ok_or_else(|| {
                inv(format!(
                    "\"{n}\" is not one of the track frames {:?}",
                    topo.frames
                ))
            })
        };
        let frame_x_m: Vec<f64> = (0..topo.frames.len())
            .map(|i| -(i as f64) * params.frame_spacing_m)
            .collect();
        let mut bodies = vec![Body {
            name: "carriage".into(),
            kind: BodyKind::Carriage,
            frame: frame(&topo.carriage_frame)?,
        }];
        let mut bogie_body = BTreeMap::new();
        for b in &topo.bogies {
            bogie_body.insert(b.clone(), bodies.len());
            bodies.push(Body {
                name: b.clone(),
                kind: BodyKind::Bogie,
                frame: frame(b)?,
            });
        }
        let mut magnets = Vec::new();
        let mut units = Vec::new();
        let mut primaries = Vec::new();
        for m in &topo.magnets {
            let f = frame(m)?;
            let ends = topo
                .magnet_ends
                .get(m)
                .ok_or_else(|| inv(format!("magnet {m} has no [topology.magnet_ends] entry")))?;
            for (side_name, side) in [("l", Side::Left), ("r", Side::Right)] {
                let body = bodies.len();
                let mi = magnets.len();
                bodies.push(Body {
                    name: format!("{m}-{side_name}"),
                    kind: BodyKind::Magnet,
                    frame: f,
                });
                let ui = units.len();
                for half in ["f", "b"] {
                    units.push(Unit {
                        name: format!("{m}-{side_name}{half}"),
                        magnet: mi,
                        half: if half == "f" { Half::Front } else { Half::Back },
                        partner: usize::MAX,
                    });
                }
                magnets.push(Magnet {
                    name: format!("{m}-{side_name}"),
                    body,
                    side,
                    pull: topo.arrangement.pull(side),
                    units: [ui, ui + 1],
                });
                for (end, bogie, sign) in [("front", &ends.front, 1.0), ("back", &ends.back, -1.0)]
                {
                    let bb = *bogie_body.get(bogie).ok_or_else(|| {
                        inv(format!(
                            "magnet {m} {end} end hangs on \"{bogie}\", which is not a bogie"
                        ))
                    })?;
                    let x_vehicle = frame_x_m[f] + sign * params.primary_attach_x_m;
                    primaries.push(PrimarySite {
                        magnet: mi,
                        bogie_body: bb,
                        x_on_magnet_m: sign * params.primary_attach_x_m,
                        x_on_bogie_m: x_vehicle - frame_x_m[bodies[bb].frame],
                    });
                }
            }
        }
        for u in 0..units.len() {
            let m = units[u].magnet;
            let partner_magnet = if magnets[m].side == Side::Left {
                m + 1
            } else {
                m - 1
            };
            units[u].partner = magnets[partner_magnet].units[units[u].half.index()];
        }
        let carriage_x = frame_x_m[bodies[0].frame];
        let mut pendulums = Vec::new();
        let mut load_total = 0.0;
        for p in &topo.pendulums {
            let bb = *bogie_body.get(&p.bogie).ok_or_else(|| {
                inv(format!(
                    "pendulum {} is on \"{}\", which is not a bogie",
                    p.position, p.bogie
                ))
            })?;
            let sign = match p.end.as_str() {
                "front" => 1.0,
                "back" => -1.0,
                e => {
                    return Err(inv(format!(
                        "pendulum {}: end \"{e}\" is not front or back",
                        p.position
                    )))
                }
            };
            let spring = match p.spring.as_str() {
                "aux" => SecondarySpring::Aux,
                "limit" => SecondarySpring::Limit,
                s => {
                    return Err(inv(format!(
                        "pendulum {}: spring \"{s}\" is not aux or limit",
                        p.position
                    )))
                }
            };
            if p.load_denominator <= 0.0 {
                return Err(inv(format!(
                    "pendulum {}: load_denominator must be positive",
                    p.position
                )));
            }
            let x_bogie = sign * params.frame_spacing_m / 2.0;
            let x_vehicle = frame_x_m[bodies[bb].frame] + x_bogie;
            for side in [Side::Left, Side::Right] {
                load_total += 1.0 / p.load_denominator;
                pendulums.push(PendulumSite {
                    position: p.position,
                    bogie_body: bb,
                    x_on_bogie_m: x_bogie,
                    x_on_carriage_m: x_vehicle - carriage_x,
                    side,
                    spring,
                    load_share: 1.0 / p.load_denominator,
                });
            }
        }
        if (load_total - 1.0).abs() > 1e-9 {
            return Err(inv(format!(
                "pendulum loads add up to {load_total:.6} of m_c g, not 1"
            )));
        }
        let limits = [
            ("track frames", topo.frames.len(), crate::system::MAX_FRAMES),
            ("bodies", bodies.len(), crate::system::MAX_BODIES),
            ("control units", units.len(), crate::system::MAX_UNITS),
        ];
        for (what, n, max) in limits {
            if n > max {
                return Err(inv(format!("{n} {what}: the model supports at most {max}")));
            }
        }
        let sensor_offset_m = vec![0.0; units.len()];
        let mut v = Vehicle {
            name,
            params,
            table: BTreeMap::new(),
            frame_names: topo.frames.clone(),
            frame_x_m,
            bodies,
            magnets,
            units,
            primaries,
            pendulums,
            carriage: 0,
            arrangement: topo.arrangement,
            secondary_springs: topo.secondary_springs,
            sensor_offset_m,
            topo,
        };
        for (k, p) in table {
            if let Some(unit) = sensor_offset_unit(&k) {
                let i = v
                    .unit_index(unit)
                    .ok_or_else(|| inv(format!("{k}: no unit {unit}")))?;
                v.sensor_offset_m[i] = p.value * 1e-3;
            }
            v.table.insert(k, p);
        }
        Ok(v)
    }

    pub fn unit_index(&self, name: &str) -> Option<usize> {
        self.units.iter().position(|u| u.name == name)
    }

    /// Overrides one parameter (`kp_v_per_m=2e5`, `load_split=0.03`, `sensor_offset_mm.t1-lf=0.4`),
    /// with the same checks as the file.
    pub fn set(&mut self, key: &str, value: f64) -> Result<(), VehicleError> {
        let err = |message: String| VehicleError::Set {
            key: key.into(),
            message,
        };
        if let Some(unit) = sensor_offset_unit(key) {
            let i = self
                .unit_index(unit)
                .ok_or_else(|| err(format!("no control unit named {unit}")))?;
            self.sensor_offset_m[i] = value * 1e-3;
            self.table.insert(
                key.into(),
                Param {
                    value,
                    unit: "mm".into(),
                    source: "estimated".into(),
                    sigma_rel: None,
                    sigma: None,
                    note: "set on the command line".into(),
                },
            );
            return Ok(());
        }
        let mut table = self.table.clone();
        let p = table.get_mut(key).ok_or_else(|| {
            err(format!(
                "no parameter named {key} (see the vehicle file's [parameters])"
            ))
        })?;
        p.value = value;
        p.note = format!("{} (overridden by --set)", p.note);
        let params = Params::from_table(&table, "--set").map_err(|e| err(e.to_string()))?;
        if key == "frame_spacing_m" || key == "primary_attach_x_m" {
            let offsets = self.sensor_offset_m.clone();
            let mut v = Vehicle::build(self.name.clone(), self.topo.clone(), table, "--set")
                .map_err(|e| err(e.to_string()))?;
            v.sensor_offset_m = offsets;
            *self = v;
            return Ok(());
        }
        self.params = params;
        self.table = table;
        Ok(())
    }

    pub fn total_mass(&self) -> f64 {
        let p = &self.params;
        p.carriage_mass_kg
            + p.bogie_mass_kg
                * self
                    .bodies
                    .iter()
                    .filter(|b| b.kind == BodyKind::Bogie)
                    .count() as f64
            + p.magnet_mass_kg * self.magnets.len() as f64
    }

    pub fn mass(&self, body: usize) -> f64 {
        match self.bodies[body].kind {
            BodyKind::Carriage => self.params.carriage_mass_kg,
            BodyKind::Bogie => self.params.bogie_mass_kg,
            BodyKind::Magnet => self.params.magnet_mass_kg,
        }
    }

    pub fn inertia(&self, body: usize) -> f64 {
        match self.bodies[body].kind {
            BodyKind::Carriage => self.params.carriage_inertia_kgm2,
            BodyKind::Bogie => self.params.bogie_inertia_kgm2,
            BodyKind::Magnet => self.params.magnet_inertia_kgm2,
        }
    }

    /// Extent of the vehicle behind the front frame: the rearmost point (m, negative) and the
    /// frontmost (positive), for checking that a run stays on the line.
    pub fn extent_m(&self) -> (f64, f64) {
        let half = self.params.frame_spacing_m / 2.0;
        let last = *self.frame_x_m.last().unwrap_or(&0.0);
        (last - half, half)
    }

    /// Where a run starts by default: the front frame's line position that puts the vehicle's
    /// rear 1 m onto the line.
    pub fn default_start_s_m(&self) -> f64 {
        -self.extent_m().0 + 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub fn tr08() -> Vehicle {
        Vehicle::parse(include_str!("../../data/vehicle/tr08.toml"), "tr08.toml").unwrap()
    }

    #[test]
    fn tr08_has_17_bodies_24_units_and_the_paper_topology() {
        let v = tr08();
        assert_eq!(v.bodies.len(), 17);
        assert_eq!(v.units.len(), 24);
        assert_eq!(v.primaries.len(), 24);
        assert_eq!(v.pendulums.len(), 16);
        let names: Vec<&str> = v.units.iter().map(|u| u.name.as_str()).collect();
        assert_eq!(
            &names[..6],
            ["t1-lf", "t1-lb", "t1-rf", "t1-rb", "j1-lf", "j1-lb"]
        );
        assert_eq!(
            v.units[v.unit_index("t1-lf").unwrap()].partner,
            v.unit_index("t1-rf").unwrap()
        );
        // j1's front end hangs on t1 at its back end (x = -l_t/2 + attach offset), back end on t2.
        let j1_front = v
            .primaries
            .iter()
            .find(|p| v.magnets[p.magnet].name == "j1-l" && p.x_on_magnet_m > 0.0)
            .unwrap();
        assert_eq!(v.bodies[j1_front.bogie_body].name, "t1");
        assert!((j1_front.x_on_bogie_m - (-3.096 / 2.0)).abs() < 1e-12);
        // Pendulums evenly spaced at l_t: carriage positions +-0.5 .. +-3.5 l_t.
        let mut xs: Vec<f64> = v
            .pendulums
            .iter()
            .filter(|p| p.side == Side::Left)
            .map(|p| p.x_on_carriage_m / 3.096)
            .collect();
        xs.sort_by(f64::total_cmp);
        for (x, e) in xs.iter().zip([-3.5, -2.5, -1.5, -0.5, 0.5, 1.5, 2.5, 3.5]) {
            assert!((x - e).abs() < 1e-12);
        }
        assert!(
            (v.params.primary_cw1_nm_per_rad - 20.0 * 180.0 / std::f64::consts::PI).abs() < 1e-9
        );
    }

    #[test]
    fn set_overrides_and_rejects() {
        let mut v = tr08();
        v.set("load_split", 0.03).unwrap();
        assert_eq!(v.params.load_split, 0.03);
        assert_eq!(sensor_offset_key("t4-rb"), "sensor_offset_mm.t4-rb");
        assert_eq!(sensor_offset_unit("sensor_offset_mm.t4-rb"), Some("t4-rb"));
        assert_eq!(sensor_offset_unit("load_split"), None);
        v.set("sensor_offset_mm.t4-rb", 1.2).unwrap();
        assert!((v.sensor_offset_m[23] - 1.2e-3).abs() < 1e-15);
        assert!(v
            .set("no_such", 1.0)
            .unwrap_err()
            .to_string()
            .contains("no parameter named no_such"));
        assert!(v.set("carriage_mass_kg", -1.0).is_err());
        assert!(v.set("sensor_offset_mm.t9-lf", 1.0).is_err());
    }

    #[test]
    fn every_parameter_has_a_prior_from_the_file_or_its_source() {
        let v = tr08();
        let t = &v.table;
        // Written in the file: relative, absolute for a value about 0.
        assert!((t["aux_spring_n_per_m"].prior_sigma().unwrap() - 0.5 * 1.5e5).abs() < 1e-6);
        assert_eq!(t["load_split"].prior_sigma(), Some(0.05));
        assert!((t["primary_cy_n_per_m"].prior_sigma().unwrap() - 0.02 * 16.2e6).abs() < 1e-3);
        // Every parameter of the shipped file has one (the sensor offsets are not listed).
        for (k, p) in t {
            assert!(p.prior_sigma().is_some_and(|s| s > 0.0), "{k}");
        }
        // Absent: the source's default, and none for a 0 without an absolute sigma.
        let text = include_str!("../../data/vehicle/tr08.toml")
            .replace(
                "source = \"estimated\", sigma_rel = 0.3, note = \"eq. 35 k_v",
                "source = \"estimated\", note = \"eq. 35 k_v",
            )
            .replace(
                "source = \"paper\", sigma_rel = 0.02, note = \"chopper",
                "source = \"paper\", note = \"chopper",
            )
            .replace(
                "source = \"estimated\", sigma = 0.05,",
                "source = \"estimated\",",
            );
        let v = Vehicle::parse(&text, "v.toml").unwrap();
        assert_eq!(v.table["kv_v_s_per_m"].sigma_rel, None);
        assert!((v.table["kv_v_s_per_m"].prior_sigma().unwrap() - 0.3 * 2.0e3).abs() < 1e-9);
        assert!((v.table["chopper_limit_v"].prior_sigma().unwrap() - 0.02 * 440.0).abs() < 1e-9);
        assert_eq!(v.table["load_split"].prior_sigma(), None);
        // An override keeps the prior's width relative to the new value.
        let mut v = tr08();
        v.set("aux_spring_n_per_m", 2.0e5).unwrap();
        assert!((v.table["aux_spring_n_per_m"].prior_sigma().unwrap() - 1.0e5).abs() < 1e-6);
        // Refused: both, a negative width, an unknown key beside them.
        for (from, to, says) in [
            (
                "sigma = 0.05,",
                "sigma = 0.05, sigma_rel = 0.1,",
                "not both",
            ),
            ("sigma = 0.05,", "sigma = -0.05,", "sigma must be positive"),
            ("sigma = 0.05,", "sigma_abs = 0.05,", "sigma_abs"),
        ] {
            let text = include_str!("../../data/vehicle/tr08.toml").replace(from, to);
            let e = Vehicle::parse(&text, "v.toml").unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("v.toml"), "{e}");
        }
    }

    #[test]
    fn a_mistyped_parameter_is_refused_with_the_nearest_name() {
        let text =
            include_str!("../../data/vehicle/tr08.toml").replace("kp_v_per_m =", "kp_v_per_mm =");
        let e = Vehicle::parse(&text, "v.toml").unwrap_err().to_string();
        assert!(
            e.contains("v.toml")
                && e.contains("kp_v_per_m is missing")
                && e.contains("kp_v_per_mm is in the file"),
            "{e}"
        );
        let text = include_str!("../../data/vehicle/tr08.toml").replace(
            "[parameters]\n",
            "[parameters]\nbogie_mas_kg = { value = 1.0, unit = \"kg\", source = \"x\" }\n",
        );
        let e = Vehicle::parse(&text, "v.toml").unwrap_err().to_string();
        assert!(
            e.contains("bogie_mas_kg") && e.contains("bogie_mass_kg"),
            "{e}"
        );
    }
}
