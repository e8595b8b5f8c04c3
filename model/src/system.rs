//! The guidance system's equations of motion: 17 rigid bodies (y, phi each) in their own track
//! frames (paper eq. 26 with the inertial terms of eq. 18 and 25), primary devices, pendulums,
//! magnet halves with their coils and controllers. 116 states for the TR08 section.
//!
//! Every connection is evaluated the way eq. 31-34 do it: attachment points are placed in the
//! inertial frame from each body's track frame (`inertial_from_track`), the deformation is their
//! difference, and the force goes back to each body as a lateral force and a yaw moment about
//! its centre of mass. Gaps are measured against the rail at the point's own arc position, so
//! the rail's curvature over the magnet length (the chord offset) is in every gap.

use crate::controller::{self, ControllerGains};
use crate::line::{Line, TrackPoint};
use crate::speed::SpeedProfile;
use crate::vehicle::{BodyKind, SecondarySpring, SecondarySprings, Vehicle};
use crate::{magnet, pendulum, primary_device};

/// Index arithmetic of the state vector: `[y; phi; y'; phi'; i; z]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StateLayout {
    pub bodies: usize,
    pub units: usize,
}

impl StateLayout {
    pub fn len(&self) -> usize {
        4 * self.bodies + 2 * self.units
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn y(&self, b: usize) -> usize {
        b
    }
    pub fn phi(&self, b: usize) -> usize {
        self.bodies + b
    }
    pub fn vy(&self, b: usize) -> usize {
        2 * self.bodies + b
    }
    pub fn vphi(&self, b: usize) -> usize {
        3 * self.bodies + b
    }
    pub fn current(&self, u: usize) -> usize {
        4 * self.bodies + u
    }
    pub fn integral(&self, u: usize) -> usize {
        4 * self.bodies + self.units + u
    }
}

/// How near a run came, over every evaluation of its right-hand side, to the thresholds past
/// which some parameters act at all: a magnet end's gap against the skid clearance (contact
/// stiffness, damping and friction act only below it) and the control law's voltage against
/// the chopper's limit. A parameter whose threshold was never reached changes no evaluation
/// when stepped, so its sensitivity is exactly zero without a simulation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extremes {
    pub closest_end_gap_m: f64,
    pub peak_demand_v: f64,
}

impl Default for Extremes {
    fn default() -> Self {
        Extremes {
            closest_end_gap_m: f64::INFINITY,
            peak_demand_v: 0.0,
        }
    }
}

impl Extremes {
    pub fn merge(self, other: Extremes) -> Extremes {
        Extremes {
            closest_end_gap_m: self.closest_end_gap_m.min(other.closest_end_gap_m),
            peak_demand_v: self.peak_demand_v.max(other.peak_demand_v),
        }
    }
}

/// Everything observable at one instant (what the run tables hold).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observation {
    pub s_front_m: f64,
    pub speed_mps: f64,
    /// Gap the unit's sensor reads (true gap + installation offset), m.
    pub sensor_gap_m: Vec<f64>,
    pub true_gap_m: Vec<f64>,
    /// d(true gap)/dt at the sensor, m/s (what the controller's rate feedback uses).
    pub gap_rate_mps: Vec<f64>,
    pub current_a: Vec<f64>,
    pub voltage_v: Vec<f64>,
    /// Each unit's PI integrator state (the integral of its differential gap error), m*s.
    pub integral_m_s: Vec<f64>,
    pub force_n: Vec<f64>,
    /// Gap at the front and back end of every magnet, m.
    pub edge_gap_m: Vec<[f64; 2]>,
    /// Contact force where a magnet end meets the rail (front, back), N; 0 when clear.
    pub contact_n: Vec<[f64; 2]>,
    /// Each pendulum's lateral deflection (carriage point minus bogie point along the bogie's
    /// track normal), m, and its limit spring's force (0 within the clearance), N.
    pub pendulum_lateral_m: Vec<f64>,
    pub limit_spring_n: Vec<f64>,
}

/// Where a body is (eq. 31): its centre in the inertial plane and its absolute heading (the
/// track frame's psi plus the body's yaw), so a point given in the body's own frame (x along
/// the body, w across it) can be placed in the inertial plane.
#[derive(Clone, Copy, Default)]
struct BodyPose {
    com: [f64; 2],
    cos_h: f64,
    sin_h: f64,
    yaw_abs: f64,
}

impl BodyPose {
    /// The body-frame point (x along, w across) in the inertial plane.
    #[inline]
    fn inertial_from_body(&self, x: f64, w: f64) -> [f64; 2] {
        [
            self.com[0] + x * self.cos_h - w * self.sin_h,
            self.com[1] + x * self.sin_h + w * self.cos_h,
        ]
    }
}

#[inline]
fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

#[inline]
fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// Lateral forces and yaw moments on every body, each in its own track frame.
struct Loads {
    fy: [f64; MAX_BODIES],
    mz: [f64; MAX_BODIES],
    normals: [[f64; 2]; MAX_BODIES],
}

/// Bodies and units a vehicle may have: the right-hand side keeps its work arrays on the stack
/// (no allocation per evaluation; it runs ~10^5 times a run).
pub const MAX_BODIES: usize = 64;
pub const MAX_UNITS: usize = 64;
pub const MAX_FRAMES: usize = 16;

impl Loads {
    /// A force (inertial vector) at an inertial point on body `b`.
    #[inline]
    fn apply(&mut self, b: usize, poses: &[BodyPose], at: [f64; 2], f: [f64; 2]) {
        self.fy[b] += dot(f, self.normals[b]);
        let r = sub(at, poses[b].com);
        self.mz[b] += r[0] * f[1] - r[1] * f[0];
    }
}

/// How the track frames move: along the speed profile, or held at one place (settling).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motion {
    Profile { s_front0_m: f64 },
    Hold { s_front_m: f64 },
}

pub struct GuidanceSystem<'a> {
    pub vehicle: &'a Vehicle,
    pub line: &'a Line,
    pub speed: &'a SpeedProfile,
    pub motion: Motion,
    pub layout: StateLayout,
    gains: ControllerGains,
    mass: Vec<f64>,
    inertia: Vec<f64>,
    /// Bogies in front of and behind the eddy-current brake's frame (torque +M, -M).
    eddy: Option<(usize, usize, usize)>,
    /// Static tension of each primary device at the nominal gap and bias current: one half
    /// magnet's attraction (a magnet has two halves and two devices).
    preload_n: f64,
    /// The (frame, half) rail points the units read: left and right halves at one position
    /// see the same rail point, so each is looked up once per evaluation.
    unit_rails: Vec<(usize, usize, f64)>,
    /// Per unit what its sensor loop reads, looked up once (not through magnet and body on
    /// every evaluation).
    unit_sites: Vec<UnitSite>,
    /// The primary devices' joint torsion stiffness in series, and each pendulum's load.
    torsion_nm_per_rad: f64,
    pendulum_load_n: Vec<f64>,
    /// Per-evaluation work space, sized to the vehicle once (not re-initialised at the
    /// maximum sizes on every call of the right-hand side).
    scratch: std::cell::RefCell<Scratch>,
    /// Over every evaluation so far (see [`Extremes`]).
    extremes: std::cell::Cell<Extremes>,
    /// The last evaluation's mode (see [`GuidanceSystem::mode`]).
    mode: std::cell::Cell<u128>,
}

/// A unit's sensor: its magnet's body and frame, the sensor point in the body frame, the
/// magnet's pull.
#[derive(Clone, Copy)]
struct UnitSite {
    body: usize,
    frame: usize,
    half: usize,
    x_m: f64,
    w_m: f64,
    pull: f64,
}

#[derive(Default)]
struct Scratch {
    frames: Vec<TrackPoint>,
    poses: Vec<BodyPose>,
    /// The rail under each frame's front and back halves (`unit_rails`).
    rails: Vec<[TrackPoint; 2]>,
    /// The rail under each frame's magnet ends, for the observation.
    end_rails: Vec<[Option<TrackPoint>; 2]>,
    /// Per unit: true gap at its sensor, its rate, and the rail normal there.
    gap: Vec<f64>,
    gap_rate: Vec<f64>,
    normals: Vec<[f64; 2]>,
    /// Every half magnet's gap profile and current, in magnet order (front half, back half).
    halves: magnet::HalfMagnets,
}

impl<'a> GuidanceSystem<'a> {
    pub fn new(
        vehicle: &'a Vehicle,
        line: &'a Line,
        speed: &'a SpeedProfile,
        motion: Motion,
    ) -> Self {
        let p = &vehicle.params;
        let layout = StateLayout {
            bodies: vehicle.bodies.len(),
            units: vehicle.units.len(),
        };
        let gains = ControllerGains {
            kp: p.kp_v_per_m,
            ki: p.ki_v_per_ms,
            kv: p.kv_v_s_per_m,
            kc: p.kc_v_per_a,
            i0: p.bias_current_a,
            u0: p.bias_current_a * p.coil_resistance_ohm,
            u_max: p.chopper_limit_v,
        };
        let mass = (0..layout.bodies).map(|b| vehicle.mass(b)).collect();
        let inertia = (0..layout.bodies).map(|b| vehicle.inertia(b)).collect();
        // The brake sits on the one frame with neither bogie nor magnet (j2), between two bogies.
        let used: Vec<usize> = vehicle
            .bodies
            .iter()
            .filter(|b| b.kind != BodyKind::Carriage)
            .map(|b| b.frame)
            .collect();
        let eddy = (1..vehicle.frame_names.len().saturating_sub(1))
            .find(|f| !used.contains(f))
            .and_then(|f| {
                let front = vehicle
                    .bodies
                    .iter()
                    .position(|b| b.kind == BodyKind::Bogie && b.frame == f - 1)?;
                let back = vehicle
                    .bodies
                    .iter()
                    .position(|b| b.kind == BodyKind::Bogie && b.frame == f + 1)?;
                Some((f, front, back))
            });
        let preload_n = magnet::attraction_n(
            p.magnet_constant_nm2_per_a2,
            p.bias_current_a,
            p.nominal_gap_m,
        );
        let mut unit_rails: Vec<(usize, usize, f64)> = Vec::new();
        for unit in &vehicle.units {
            let frame = vehicle.bodies[vehicle.magnets[unit.magnet].body].frame;
            let k = unit.half.index();
            if !unit_rails.iter().any(|r| (r.0, r.1) == (frame, k)) {
                unit_rails.push((frame, k, unit.half.sign() * (p.magnet_length_m / 4.0)));
            }
        }
        let unit_sites = vehicle
            .units
            .iter()
            .map(|unit| {
                let mag = &vehicle.magnets[unit.magnet];
                UnitSite {
                    body: mag.body,
                    frame: vehicle.bodies[mag.body].frame,
                    half: unit.half.index(),
                    x_m: unit.half.sign() * (p.magnet_length_m / 4.0),
                    w_m: mag.side.sign() * p.magnet_lateral_m,
                    pull: mag.pull,
                }
            })
            .collect();
        let pendulum_load_n = vehicle
            .pendulums
            .iter()
            .map(|site| {
                let head = if site.x_on_carriage_m > 0.0 {
                    1.0
                } else {
                    -1.0
                };
                site.load_share * p.carriage_mass_kg * p.gravity_mps2 * (1.0 + head * p.load_split)
            })
            .collect();
        GuidanceSystem {
            vehicle,
            line,
            speed,
            motion,
            layout,
            gains,
            mass,
            inertia,
            eddy,
            preload_n,
            unit_rails,
            unit_sites,
            torsion_nm_per_rad: primary_device::torsion_stiffness(
                p.primary_cw1_nm_per_rad,
                p.primary_cw2_nm_per_rad,
            ),
            pendulum_load_n,
            scratch: std::cell::RefCell::new(Scratch {
                frames: vec![TrackPoint::default(); vehicle.frame_names.len()],
                poses: vec![BodyPose::default(); vehicle.bodies.len()],
                rails: vec![[TrackPoint::default(); 2]; vehicle.frame_names.len()],
                end_rails: vec![[None; 2]; vehicle.frame_names.len()],
                gap: vec![0.0; vehicle.units.len()],
                gap_rate: vec![0.0; vehicle.units.len()],
                normals: vec![[0.0; 2]; vehicle.units.len()],
                halves: magnet::HalfMagnets::new(2 * vehicle.magnets.len()),
            }),
            extremes: Default::default(),
            mode: Default::default(),
        }
    }

    /// Which of the model's switches the last evaluation found closed, as
    /// [`crate::solver::integrate_moded`] reads it: in the low 64 bits the contacts (a bit for
    /// each magnet end on its skid, 48, then each pendulum on its limit spring), in the high 64
    /// the limits (each chopper at its voltage limit, 24 from bit 64, then each coil held at
    /// zero current, 24 from bit 88). A larger vehicle's bits wrap: the mode
    /// then names a pattern of switches, not each one, which is all its reader compares.
    pub fn mode(&self) -> u128 {
        self.mode.get()
    }

    /// What every evaluation so far came closest to (from `start`: a paused run's).
    pub fn extremes(&self) -> Extremes {
        self.extremes.get()
    }

    pub fn set_extremes(&self, start: Extremes) {
        self.extremes.set(start);
    }

    /// State at rest on the centre line: no offsets, bias currents, empty integrators.
    pub fn nominal_state(&self) -> Vec<f64> {
        let mut x = vec![0.0; self.layout.len()];
        for u in 0..self.layout.units {
            x[self.layout.current(u)] = self.vehicle.params.bias_current_a;
        }
        x
    }

    /// The state an output sample holds: every body's offset, yaw and their rates, every
    /// unit's current and integrator; the rest (the coils' bias) as [`Self::nominal_state`].
    pub fn state_at(&self, s: &crate::simulate::Sample) -> Vec<f64> {
        let l = self.layout;
        let mut x = self.nominal_state();
        for b in 0..l.bodies {
            x[l.y(b)] = s.y_m[b];
            x[l.phi(b)] = s.yaw_rad[b];
            x[l.vy(b)] = s.vy_mps[b];
            x[l.vphi(b)] = s.yaw_rate_radps[b];
        }
        for u in 0..l.units {
            x[l.current(u)] = s.obs.current_a[u];
            x[l.integral(u)] = s.obs.integral_m_s[u];
        }
        x
    }

    /// Front frame's arc position, speed and acceleration at `t`.
    #[inline]
    pub fn kinematics(&self, t: f64) -> (f64, f64, f64) {
        match self.motion {
            Motion::Profile { s_front0_m } => {
                let (d, v, a) = self.speed.at(t);
                (s_front0_m + d, v, a)
            }
            Motion::Hold { s_front_m } => (s_front_m, 0.0, 0.0),
        }
    }

    /// `dx = f(t, x)`; with `obs`, also fills what the sensors and the edges see.
    #[inline]
    pub fn eval(&self, t: f64, x: &[f64], dx: &mut [f64], obs: Option<&mut Observation>) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { self.eval_avx2(t, x, dx, obs) };
        }
        self.eval_portable(t, x, dx, obs)
    }

    /// The same code compiled for AVX2: the half magnets' loops run four lanes wide instead of
    /// two. No FMA: every operation rounds as the portable build's does, so both give the
    /// same bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn eval_avx2(&self, t: f64, x: &[f64], dx: &mut [f64], obs: Option<&mut Observation>) {
        self.eval_portable(t, x, dx, obs)
    }

    #[inline(always)]
    fn eval_portable(&self, t: f64, x: &[f64], dx: &mut [f64], mut obs: Option<&mut Observation>) {
        let v = self.vehicle;
        let p = &v.params;
        let l = self.layout;
        let mut mode = 0u128;
        let (s_front, speed, accel) = self.kinematics(t);
        let nf = v.frame_names.len();
        let mut scratch = self.scratch.borrow_mut();
        let Scratch {
            frames,
            poses,
            rails,
            end_rails,
            gap,
            gap_rate,
            normals,
            halves,
        } = &mut *scratch;
        for (n, fr) in frames.iter_mut().enumerate() {
            *fr = self.line.at(s_front + v.frame_x_m[n]);
        }
        for (b, body) in v.bodies.iter().enumerate() {
            let tp = &frames[body.frame];
            let nrm = tp.normal();
            let y = x[l.y(b)];
            let h = tp.psi + x[l.phi(b)];
            let (sin_h, cos_h) = crate::line::rotate(tp.sin_psi, tp.cos_psi, x[l.phi(b)]);
            poses[b] = BodyPose {
                com: [tp.x + y * nrm[0], tp.y + y * nrm[1]],
                cos_h,
                sin_h,
                yaw_abs: h,
            };
        }
        let mut loads = Loads {
            fy: [0.0; MAX_BODIES],
            mz: [0.0; MAX_BODIES],
            normals: [[0.0; 2]; MAX_BODIES],
        };
        for (b, body) in v.bodies.iter().enumerate() {
            loads.normals[b] = frames[body.frame].normal();
        }
        let rate_at = |b: usize, xb: f64| x[l.vy(b)] + xb * x[l.vphi(b)];

        // Primary devices (eq. 27-28).
        for site in &v.primaries {
            let mag = &v.magnets[site.magnet];
            let (bm, bb) = (mag.body, site.bogie_body);
            let w_in_body = mag.side.sign() * p.magnet_lateral_m;
            let magnet_joint_in_inertial =
                poses[bm].inertial_from_body(site.x_on_magnet_m, w_in_body);
            let bogie_joint_in_inertial =
                poses[bb].inertial_from_body(site.x_on_bogie_m, w_in_body);
            // The device acts across the magnet: along its body-frame w axis.
            let axis = [-poses[bm].sin_h, poses[bm].cos_h];
            let deflection_m = dot(sub(bogie_joint_in_inertial, magnet_joint_in_inertial), axis);
            let rate = rate_at(bb, site.x_on_bogie_m) - rate_at(bm, site.x_on_magnet_m);
            // The magnet's bias attraction is held by its two devices as a static preload.
            let f = primary_device::radial_force_n(
                p.primary_cy_n_per_m,
                p.primary_damping_ns_per_m,
                deflection_m,
                rate,
            ) - mag.pull * self.preload_n;
            loads.apply(
                bm,
                poses,
                magnet_joint_in_inertial,
                [f * axis[0], f * axis[1]],
            );
            loads.apply(
                bb,
                poses,
                bogie_joint_in_inertial,
                [-f * axis[0], -f * axis[1]],
            );
            let m = self.torsion_nm_per_rad * (poses[bb].yaw_abs - poses[bm].yaw_abs);
            loads.mz[bm] += m;
            loads.mz[bb] -= m;
        }

        // Pendulums with their y-springs (eq. 29-34).
        let c = v.carriage;
        for (pi, site) in v.pendulums.iter().enumerate() {
            let bb = site.bogie_body;
            let w_in_body = site.side.sign() * p.pendulum_lateral_m;
            let bogie_pivot_in_inertial =
                poses[bb].inertial_from_body(site.x_on_bogie_m, w_in_body);
            let carriage_pivot_in_inertial =
                poses[c].inertial_from_body(site.x_on_carriage_m, w_in_body);
            let rod = sub(carriage_pivot_in_inertial, bogie_pivot_in_inertial);
            let swing = dot(rod, rod).sqrt();
            let load = self.pendulum_load_n[pi];
            let mut cb = pendulum::swing_stiffness(load, p.pendulum_length_m, swing);
            let fb = &frames[v.bodies[bb].frame];
            let (nb, tb) = (fb.normal(), fb.tangent());
            let aux = if site.spring == SecondarySpring::Aux {
                p.aux_spring_n_per_m
            } else {
                0.0
            };
            let mut f = match v.secondary_springs {
                // Eq. 33-34 as written: C_b (pendulum plus y-spring) along r12.
                SecondarySprings::AlongRod => {
                    cb += aux;
                    [cb * rod[0], cb * rod[1]]
                }
                // The pendulum's gravity stiffness along r12, the y-spring along y only, the
                // longitudinal rods' stiffness along x.
                SecondarySprings::ByAxis => {
                    let (ry, rx) = (
                        aux * dot(rod, nb),
                        p.secondary_longitudinal_n_per_m * dot(rod, tb),
                    );
                    [
                        cb * rod[0] + ry * nb[0] + rx * tb[0],
                        cb * rod[1] + ry * nb[1] + rx * tb[1],
                    ]
                }
            };
            if site.spring == SecondarySpring::Limit {
                let fl = pendulum::limit_force_n(
                    p.limit_spring_n_per_m,
                    p.limit_clearance_m,
                    dot(rod, nb),
                );
                f[0] += fl * nb[0];
                f[1] += fl * nb[1];
                if fl != 0.0 {
                    mode |= 1u128 << (48 + pi % 16);
                }
                if let Some(o) = obs.as_deref_mut() {
                    o.limit_spring_n[pi] = fl;
                }
            }
            if let Some(o) = obs.as_deref_mut() {
                o.pendulum_lateral_m[pi] = dot(rod, nb);
            }
            let dvy = rate_at(c, site.x_on_carriage_m) - rate_at(bb, site.x_on_bogie_m);
            let dvx = -w_in_body * (x[l.vphi(c)] - x[l.vphi(bb)]);
            f[0] += p.secondary_damping_ns_per_m * (dvx * tb[0] + dvy * nb[0]);
            f[1] += p.secondary_damping_ns_per_m * (dvx * tb[1] + dvy * nb[1]);
            loads.apply(bb, poses, bogie_pivot_in_inertial, f);
            loads.apply(c, poses, carriage_pivot_in_inertial, [-f[0], -f[1]]);
        }

        // Magnet halves: gap at the sensor, coil, controller (eq. 35).
        let half_len = p.magnet_length_m / 4.0;
        for &(frame, k, xu) in &self.unit_rails {
            rails[frame][k] = self.line.at(frames[frame].s + xu);
        }
        for (u, site) in self.unit_sites.iter().enumerate() {
            let bm = site.body;
            let fr = &frames[site.frame];
            let sensor_in_inertial = poses[bm].inertial_from_body(site.x_m, site.w_m);
            let rail = &rails[site.frame][site.half];
            let nrm = rail.normal();
            let offset_in_track_m = dot(sub(sensor_in_inertial, [rail.x, rail.y]), nrm) - site.w_m;
            // A displacement along the pull closes the gap.
            gap[u] = p.nominal_gap_m - site.pull * offset_in_track_m;
            // Its rate exactly: the sensor point's inertial velocity (the frame's motion, the
            // body's offset rate and its absolute yaw rate) against the rail point, which
            // runs along at V while its normal turns at V kappa.
            let (tf, nf) = (fr.tangent(), fr.normal());
            let (y, vy) = (x[l.y(bm)], x[l.vy(bm)]);
            let omega = speed * fr.kappa + x[l.vphi(bm)];
            let arm = sub(sensor_in_inertial, poses[bm].com);
            let sensor_velocity = [
                (speed - y * speed * fr.kappa) * tf[0] + vy * nf[0] - omega * arm[1],
                (speed - y * speed * fr.kappa) * tf[1] + vy * nf[1] + omega * arm[0],
            ];
            let tr = rail.tangent();
            let rel = sub(sensor_in_inertial, [rail.x, rail.y]);
            let offset_rate_in_track =
                dot(sub(sensor_velocity, [speed * tr[0], speed * tr[1]]), nrm)
                    - speed * rail.kappa * dot(rel, tr);
            gap_rate[u] = -site.pull * offset_rate_in_track;
            normals[u] = nrm;
        }
        let mut commands = [controller::Command {
            voltage_v: 0.0,
            demand_v: 0.0,
            error_m: 0.0,
            winds_up: false,
        }; MAX_UNITS];
        for (u, unit) in v.units.iter().enumerate() {
            let own = gap[u] + v.sensor_offset_m[u];
            let partner = gap[unit.partner] + v.sensor_offset_m[unit.partner];
            let i = x[l.current(u)];
            commands[u] =
                controller::command(&self.gains, own, partner, x[l.integral(u)], gap_rate[u], i);
        }
        let mut extremes = self.extremes.get();
        for (u, unit) in v.units.iter().enumerate() {
            let i = x[l.current(u)];
            let volt = commands[u].voltage_v;
            extremes.peak_demand_v = extremes.peak_demand_v.max(commands[u].demand_v.abs());
            if volt != commands[u].demand_v {
                mode |= 1u128 << (64 + u % 24);
            }
            let (rate, held) = magnet::current_rate_held(
                p.magnet_constant_nm2_per_a2,
                p.coil_resistance_ohm,
                volt,
                i,
                gap[u],
                gap_rate[u],
            );
            dx[l.current(u)] = rate;
            if held {
                mode |= 1u128 << (88 + u % 24);
            }
            dx[l.integral(u)] = commands[u].integrator_rate(&commands[unit.partner]);
            if let Some(o) = obs.as_deref_mut() {
                o.sensor_gap_m[u] = gap[u] + v.sensor_offset_m[u];
                o.true_gap_m[u] = gap[u];
                // The coil's current cannot be negative; a step's overshoot below zero is a
                // numerical excursion the current rate pulls back within a millisecond.
                o.current_a[u] = i.max(0.0);
                o.voltage_v[u] = volt;
                o.gap_rate_mps[u] = gap_rate[u];
                o.integral_m_s[u] = x[l.integral(u)];
            }
        }

        // Each half magnet's attraction along its length, from the gap profile through its
        // magnet's two sensors; contact and friction where an end reaches the rail.
        let i_over_gap_max = p.bias_current_a / p.saturation_gap_m;
        let half_span = p.magnet_length_m / 2.0;
        // All halves' attractions at once (laid out as arrays, vectorised), then their loads.
        for (mi, mag) in v.magnets.iter().enumerate() {
            let fr = &frames[v.bodies[mag.body].frame];
            let [uf, ub] = mag.units;
            let profile = magnet::GapProfile::through_sensors(
                gap[uf],
                gap[ub],
                half_len,
                mag.pull * fr.kappa / 2.0,
            );
            halves.set(2 * mi, x[l.current(uf)], &profile, 0.0, half_span);
            halves.set(2 * mi + 1, x[l.current(ub)], &profile, -half_span, 0.0);
        }
        halves.attract(p.magnet_constant_nm2_per_a2, i_over_gap_max);
        for (mi, mag) in v.magnets.iter().enumerate() {
            let bm = mag.body;
            let fr = &frames[v.bodies[bm].frame];
            let w = mag.side.sign() * p.magnet_lateral_m;
            let [uf, ub] = mag.units;
            let profile = magnet::GapProfile::through_sensors(
                gap[uf],
                gap[ub],
                half_len,
                mag.pull * fr.kappa / 2.0,
            );
            for (k, (u, x0, x1)) in [(uf, 0.0, half_span), (ub, -half_span, 0.0)]
                .into_iter()
                .enumerate()
            {
                let (f, x_at) = (halves.force_n[2 * mi + k], halves.x_at[2 * mi + k]);
                let nrm = normals[u];
                let at = poses[bm].inertial_from_body(x_at, w);
                loads.apply(
                    bm,
                    poses,
                    at,
                    [mag.pull * f * nrm[0], mag.pull * f * nrm[1]],
                );
                // The end of this half: front half's front end, back half's back end.
                let x_end = if k == 0 { x1 } else { x0 };
                let gap_end = profile.at(x_end);
                extremes.closest_end_gap_m = extremes.closest_end_gap_m.min(gap_end);
                let n = if gap_end < p.skid_clearance_m {
                    let rate_end = -mag.pull
                        * (rate_at(bm, x_end) - speed * fr.dkappa_ds * x_end * x_end / 2.0);
                    magnet::contact_n(
                        gap_end,
                        rate_end,
                        p.skid_clearance_m,
                        p.contact_stiffness_n_per_m,
                        p.contact_damping_ns_per_m,
                    )
                } else {
                    0.0
                };
                if n > 0.0 {
                    mode |= 1u128 << ((2 * mi + k) % 48);
                    let end_at = poses[bm].inertial_from_body(x_end, w);
                    // Pushes the magnet off the rail; friction drags it against the motion.
                    let drag = p.friction_mu * n * speed / (speed.abs() + 0.01);
                    let tangent = [nrm[1], -nrm[0]];
                    loads.apply(
                        bm,
                        poses,
                        end_at,
                        [
                            -mag.pull * n * nrm[0] - drag * tangent[0],
                            -mag.pull * n * nrm[1] - drag * tangent[1],
                        ],
                    );
                }
                if let Some(o) = obs.as_deref_mut() {
                    o.force_n[u] = f;
                    o.contact_n[mi][k] = n;
                }
            }
        }

        self.extremes.set(extremes);
        self.mode.set(mode);
        if let Some((f, front, back)) = self.eddy {
            let m = p.eddy_brake_yaw_nm_m * frames[f].kappa;
            loads.mz[front] += m;
            loads.mz[back] -= m;
        }

        // Rigid bodies in their track frames (eq. 26 with eq. 18 and 25, general V(t)).
        let mut cant = [(0.0, 1.0); MAX_FRAMES];
        for (c, fr) in cant.iter_mut().zip(frames.iter()).take(nf) {
            *c = crate::line::rotate(0.0, 1.0, fr.theta);
        }
        for b in 0..l.bodies {
            let frame = v.bodies[b].frame;
            let fr = &frames[frame];
            let (st, ct) = cant[frame];
            let y = x[l.y(b)];
            dx[l.y(b)] = x[l.vy(b)];
            dx[l.phi(b)] = x[l.vphi(b)];
            dx[l.vy(b)] = loads.fy[b] / self.mass[b] - speed * speed * fr.kappa * ct
                + p.gravity_mps2 * st
                + speed * speed * fr.kappa * fr.kappa * y;
            dx[l.vphi(b)] = loads.mz[b] / self.inertia[b]
                - (speed * speed * fr.dkappa_ds + accel * fr.kappa) * ct;
        }

        if let Some(o) = obs {
            o.s_front_m = s_front;
            o.speed_mps = speed;
            // Both magnets of a frame end at the same arc positions: one lookup per end.
            end_rails.iter_mut().for_each(|r| *r = [None; 2]);
            for (mi, mag) in v.magnets.iter().enumerate() {
                let frame = v.bodies[mag.body].frame;
                let fr = &frames[frame];
                let w = mag.side.sign() * p.magnet_lateral_m;
                for (k, xe) in [p.magnet_length_m / 2.0, -p.magnet_length_m / 2.0]
                    .into_iter()
                    .enumerate()
                {
                    let end_in_inertial = poses[mag.body].inertial_from_body(xe, w);
                    let rail = *end_rails[frame][k].get_or_insert_with(|| self.line.at(fr.s + xe));
                    // The end's lateral offset in the rail's track frame, from where it sits
                    // at the nominal gap.
                    let offset_in_track_m =
                        dot(sub(end_in_inertial, [rail.x, rail.y]), rail.normal()) - w;
                    o.edge_gap_m[mi][k] = p.nominal_gap_m - mag.pull * offset_in_track_m;
                }
            }
        }
    }

    pub fn new_observation(&self) -> Observation {
        let nu = self.layout.units;
        Observation {
            s_front_m: 0.0,
            speed_mps: 0.0,
            sensor_gap_m: vec![0.0; nu],
            true_gap_m: vec![0.0; nu],
            gap_rate_mps: vec![0.0; nu],
            integral_m_s: vec![0.0; nu],
            current_a: vec![0.0; nu],
            voltage_v: vec![0.0; nu],
            force_n: vec![0.0; nu],
            edge_gap_m: vec![[0.0; 2]; self.vehicle.magnets.len()],
            contact_n: vec![[0.0; 2]; self.vehicle.magnets.len()],
            pendulum_lateral_m: vec![0.0; self.vehicle.pendulums.len()],
            limit_spring_n: vec![0.0; self.vehicle.pendulums.len()],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The right-hand side dispatched at run time (AVX2 where the CPU has it) gives the
    /// portable build's bits: on the arc, in the transition, with every state moved off its
    /// rest value and the observation filled.
    #[test]
    fn the_avx2_build_gives_the_portable_bits() {
        let v = Vehicle::parse(include_str!("../../data/vehicle/tr08.toml"), "tr08.toml").unwrap();
        let line = Line::parse(
            include_str!("../../data/line/jiading-curve.toml"),
            "jiading-curve.toml",
        )
        .unwrap();
        let speed = SpeedProfile::constant(60.0 / 3.6, 10.0).unwrap();
        for s_front in [200.0, 300.0, 450.0] {
            let sys = GuidanceSystem::new(
                &v,
                &line,
                &speed,
                Motion::Profile {
                    s_front0_m: s_front,
                },
            );
            let mut x = sys.nominal_state();
            for (j, xj) in x.iter_mut().enumerate() {
                // Small, different moves: 0.1-1 mm, mrad, mm/s, 0.1-1 A.
                *xj += 1e-4 * ((j * 7919 % 23) as f64 - 11.0) / 11.0
                    * (1.0 + 1e3 * (j >= 68) as u8 as f64);
            }
            let (mut a, mut b) = (vec![0.0; x.len()], vec![0.0; x.len()]);
            let (mut oa, mut ob) = (sys.new_observation(), sys.new_observation());
            sys.eval(1.0, &x, &mut a, Some(&mut oa));
            sys.eval_portable(1.0, &x, &mut b, Some(&mut ob));
            let bits = |d: &[f64]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a), bits(&b), "at {s_front} m");
            assert_eq!(oa, ob, "observation at {s_front} m");
            assert!(a.iter().all(|d| d.is_finite()) && a.iter().any(|d| *d != 0.0));
        }
    }
}
