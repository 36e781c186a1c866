//! Measurements per period of the cilia's beat, taken by the run as it goes (the scene's
//! `[measurements]`): the particle's period-averaged velocity and its normalised form
//! U R Sp^4 / nu, the work of the actuation and the work on the particle in each period, the
//! cilium centrelines at fixed phases of one beat, the period-averaged fluid velocity in planes,
//! and massless tracers.
//!
//! Periods are the actuation's, T = 2 pi / omega steps, which is not a whole number of steps:
//! period k ends at t = k T, and every quantity at that instant is interpolated linearly between
//! the two steps around it. The first particle of the scene is the measured one. A run resumed
//! from a checkpoint starts measuring at the first period boundary after the resume step: the
//! averages of a resumed run cover its own periods only.
//!
//! This module reads the bodies and the fields it is given; it never steps or records anything.

use super::solids::SolidStage;
use crate::fluid::Fields;
use crate::fluid::links::Layout;
use crate::scene::Plan;
use crate::scene::measure::{MeasurementPlan, PlanePlan, in_plane_axes};
use glam::DVec3;

/// The measured state at one instant: what the period records are differences of.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Instant {
    time: f64,
    center: DVec3,
    /// Work of the actuation on all cilia since the start.
    actuation_work: f64,
    /// Work of the fluid on the particle since the start.
    hydrodynamic_work: f64,
}

impl Instant {
    fn lerp(&self, other: &Instant, time: f64) -> Instant {
        let f = (time - self.time) / (other.time - self.time);
        let mix = |a: f64, b: f64| a + f * (b - a);
        Instant {
            time,
            center: self.center + (other.center - self.center) * f,
            actuation_work: mix(self.actuation_work, other.actuation_work),
            hydrodynamic_work: mix(self.hydrodynamic_work, other.hydrodynamic_work),
        }
    }
}

/// Finds the ends of the periods t = k T between consecutive steps and hands back, for each
/// period seen from its start to its end, the states interpolated at both ends.
#[derive(Clone, Debug)]
pub struct PeriodClock {
    period: f64,
    last: Option<Instant>,
    boundary: Option<(u64, Instant)>,
}

impl PeriodClock {
    /// A clock of period `period` steps; a run that starts at t = 0 starts on a boundary.
    pub fn new(period: f64) -> Self {
        Self {
            period,
            last: None,
            boundary: None,
        }
    }

    /// Takes the state at `time` (after the previous call's); returns the index k of a period
    /// that ended since, with its states at (k - 1) T and k T, when the clock saw it whole.
    fn observe(&mut self, here: Instant) -> Option<(u64, Instant, Instant)> {
        let t = self.period;
        let k = (here.time / t).floor() as u64;
        let mut done = None;
        match self.last {
            None if here.time == 0.0 => self.boundary = Some((0, here)),
            Some(last) if (k as f64) * t > last.time => {
                let at = last.lerp(&here, k as f64 * t);
                if let Some((j, start)) = self.boundary
                    && j + 1 == k
                {
                    done = Some((k, start, at));
                }
                self.boundary = Some((k, at));
            }
            _ => {}
        }
        self.last = Some(here);
        done
    }

    /// The period-averaged velocity of each whole period of a trajectory sampled at the given
    /// times (for checks and for trajectories read back from a file).
    pub fn period_velocities(period: f64, samples: &[(f64, [f64; 3])]) -> Vec<(u64, [f64; 3])> {
        let mut clock = Self::new(period);
        samples
            .iter()
            .filter_map(|&(time, x)| {
                clock.observe(Instant {
                    time,
                    center: DVec3::from_array(x),
                    actuation_work: 0.0,
                    hydrodynamic_work: 0.0,
                })
            })
            .map(|(k, a, b)| (k, ((b.center - a.center) / (b.time - a.time)).to_array()))
            .collect()
    }
}

/// One period of the beat, measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeriodRecord {
    /// 1 for the first period, [0, T].
    pub index: u64,
    pub end_time: f64,
    /// The particle's centre at the end of the period.
    pub center: [f64; 3],
    /// Mean of the particle's wall-normal coordinate at the two ends of the period.
    pub height: f64,
    /// Displacement over the period divided by T.
    pub velocity: [f64; 3],
    /// velocity R Sp^4 / nu.
    pub normalised_velocity: [f64; 3],
    /// Work of the actuating forces on all cilia during the period.
    pub actuation_work: f64,
    /// Work of the fluid on the particle during the period.
    pub hydrodynamic_work: f64,
    /// The work needed to move the particle through the fluid at its period-averaged velocity
    /// U for one period, by Stokes's drag: 6 pi rho nu R |U|^2 T.
    pub drag_work: f64,
    /// drag_work / actuation_work (zero when the actuation did no work).
    pub efficiency: f64,
}

impl PeriodRecord {
    /// The record's values as (dataset name, row) pairs, for the output.
    pub fn rows(&self) -> [(&'static str, Vec<f64>); 9] {
        [
            ("end_time", vec![self.end_time]),
            ("center", self.center.to_vec()),
            ("height", vec![self.height]),
            ("velocity", self.velocity.to_vec()),
            ("normalised_velocity", self.normalised_velocity.to_vec()),
            ("actuation_work", vec![self.actuation_work]),
            ("hydrodynamic_work", vec![self.hydrodynamic_work]),
            ("drag_work", vec![self.drag_work]),
            ("efficiency", vec![self.efficiency]),
        ]
    }
}

/// The centrelines of all cilia at one phase of the sampled beat.
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeRecord {
    pub time: f64,
    /// Phase in [0, 1) of the beat, from the time of the step sampled.
    pub phase: f64,
    /// Per cilium, per layer of nodes from base to tip, the layer's mean position, flattened.
    pub centerlines: Vec<f64>,
}

/// The period-averaged fluid velocity in one plane, over one period.
#[derive(Clone, Debug, PartialEq)]
pub struct PlaneRecord {
    pub plane: usize,
    pub period: u64,
    /// (n_q, n_p, 3) flattened: the mean over the period's samples where the cell was fluid.
    pub velocity: Vec<f64>,
    /// (n_q, n_p): in how many of the period's samples the cell was fluid.
    pub samples: Vec<f64>,
}

/// What one step produced.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepRecords {
    pub periods: Vec<PeriodRecord>,
    pub shapes: Vec<ShapeRecord>,
    pub planes: Vec<PlaneRecord>,
}

/// Running sums of one plane over the current period.
struct PlaneSums {
    plan: PlanePlan,
    /// Cells along the two in-plane axes (p, q).
    extent: [usize; 2],
    velocity: Vec<[f64; 3]>,
    samples: Vec<f64>,
}

/// The period averages, over the periods after the transient.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub periods_measured: u64,
    pub periods_averaged: u64,
    pub mean_velocity: [f64; 3],
    pub mean_normalised_velocity: [f64; 3],
    pub mean_height: f64,
    pub mean_actuation_work: f64,
    pub mean_efficiency: f64,
    /// The particle's displacement from the start of the measurements to the last period end.
    pub displacement: [f64; 3],
}

impl Summary {
    /// (attribute name, value) pairs, for the output and the sweep summary.
    pub fn attributes(&self) -> Vec<(&'static str, Vec<f64>)> {
        vec![
            ("periods_measured", vec![self.periods_measured as f64]),
            ("periods_averaged", vec![self.periods_averaged as f64]),
            ("mean_velocity", self.mean_velocity.to_vec()),
            (
                "mean_normalised_velocity",
                self.mean_normalised_velocity.to_vec(),
            ),
            ("mean_height", vec![self.mean_height]),
            ("mean_actuation_work", vec![self.mean_actuation_work]),
            ("mean_efficiency", vec![self.mean_efficiency]),
            ("displacement", self.displacement.to_vec()),
        ]
    }
}

/// The physical constants the records are normalised by.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scales {
    pub period: f64,
    pub sperm_number: f64,
    /// The measured particle's outer radius (0 without particles).
    pub radius: f64,
    pub viscosity: f64,
    pub density: f64,
    /// B + b: the period of the cilia pattern plus the cilium width, the thesis's unit of
    /// transport distance.
    pub cell_length: f64,
}

impl Scales {
    /// (attribute name, value) pairs describing the normalisation, for the output.
    pub fn attributes(&self, transient: u64) -> Vec<(&'static str, Vec<f64>)> {
        vec![
            ("period", vec![self.period]),
            ("sperm_number", vec![self.sperm_number]),
            ("radius", vec![self.radius]),
            ("viscosity", vec![self.viscosity]),
            ("density", vec![self.density]),
            ("cell_length", vec![self.cell_length]),
            ("transient_periods", vec![transient as f64]),
        ]
    }
}

/// The measurements of a run in progress.
pub struct Measurements {
    plan: MeasurementPlan,
    scales: Scales,
    has_particle: bool,
    /// The state after the last step.
    last: Instant,
    clock: PeriodClock,
    start_center: Option<DVec3>,
    hydrodynamic_work: f64,
    periods: Vec<PeriodRecord>,
    /// Per cilium, the layer (from base to tip) of every node, from the rest shape.
    layers: Vec<(Vec<usize>, usize)>,
    /// The next phase of the sampled beat to record.
    next_shape: u64,
    planes: Vec<PlaneSums>,
    /// Index of the period the plane sums belong to.
    plane_period: u64,
    tracers: Vec<Vec<[f64; 3]>>,
    size: [usize; 3],
    periodic: [bool; 3],
    samples: SampleCounts,
}

/// How many velocity samples the measurements have taken since they started.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SampleCounts {
    /// Samples added to the plane averages ([`Measurements::sample_planes`]).
    pub planes: u64,
    /// Advections of the tracers ([`Measurements::advect_tracers`]).
    pub tracers: u64,
}

impl Measurements {
    /// What a plan measures: its `[measurements]`, when it has driven bodies whose beat gives the
    /// periods to measure over; `None` when the scene measures nothing.
    pub fn planned(plan: &Plan) -> Option<&MeasurementPlan> {
        plan.bodies.as_ref()?.period()?;
        plan.measurements.as_ref()
    }

    /// The measurements a plan asks for, starting at `step` with the bodies as they are; `None`
    /// when the scene measures nothing ([`Measurements::planned`]).
    pub fn new(plan: &Plan, solids: &SolidStage, step: u64) -> Option<Self> {
        let m = Self::planned(plan)?.clone();
        let bodies = plan.bodies.as_ref()?;
        let period = bodies.period()?;
        let (cell_length, _) = bodies
            .cilia
            .map(|(spec, pattern)| (pattern.spacing + spec.width, ()))
            .unwrap_or((0.0, ()));
        let scales = Scales {
            period,
            sperm_number: bodies.sperm_number.unwrap_or(0.0),
            radius: bodies
                .particles
                .first()
                .map(|p| p.spec.radius)
                .unwrap_or(0.0),
            viscosity: plan.collision.viscosity(),
            density: plan.rho0,
            cell_length,
        };
        let layers = solids
            .cilia()
            .iter()
            .map(|c| {
                let dx = c.network.positions()[..]
                    .iter()
                    .map(|x| (*x - c.base_center).dot(c.axis))
                    .collect::<Vec<_>>();
                let n = c.nodes_along.max(1);
                let spacing = dx.iter().copied().fold(0.0, f64::max) / (n - 1).max(1) as f64;
                let layer = dx
                    .iter()
                    .map(|d| {
                        ((d / spacing.max(f64::MIN_POSITIVE)).round().max(0.0) as usize).min(n - 1)
                    })
                    .collect();
                (layer, n)
            })
            .collect();
        let size = plan.layout.size;
        let planes = m
            .planes
            .iter()
            .map(|p| {
                let (a, b) = in_plane_axes(p.normal);
                let cells = size[a] * size[b];
                PlaneSums {
                    plan: *p,
                    extent: [size[a], size[b]],
                    velocity: vec![[0.0; 3]; cells],
                    samples: vec![0.0; cells],
                }
            })
            .collect();
        // Seeds inside a body at the start would stay there: leave out those within a cell of
        // a particle's outer sphere or of a cilium's rest volume.
        let bodies_at_start: Vec<(DVec3, DVec3, f64)> = solids
            .cilia()
            .iter()
            .map(|c| {
                let half_diagonal =
                    bodies.cilia.map(|(s, _)| s.width).unwrap_or(0.0) / 2.0 * 2f64.sqrt();
                (c.base_center, c.tip_position(), half_diagonal + 1.0)
            })
            .chain(
                solids
                    .particle_states()
                    .iter()
                    .zip(&bodies.particles)
                    .map(|(p, plan)| (p.center, p.center, plan.spec.radius + 1.0)),
            )
            .collect();
        let outside = |x: &[f64; 3]| {
            let x = DVec3::from_array(*x);
            bodies_at_start.iter().all(|(a, b, r)| {
                let ab = *b - *a;
                let s = if ab.length_squared() > 0.0 {
                    ((x - *a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (x - (*a + ab * s)).length() > *r
            })
        };
        let tracers = m
            .tracers
            .iter()
            .map(|t| {
                let mut seeds = t.seeds(size).unwrap_or_default();
                seeds.retain(outside);
                seeds
            })
            .collect();
        let has_particle = !solids.particles().is_empty();
        let now = step as f64;
        let here = Instant {
            time: now,
            center: solids
                .particle_states()
                .first()
                .map(|p| p.center)
                .unwrap_or(DVec3::ZERO),
            actuation_work: solids.actuation_work().iter().sum(),
            hydrodynamic_work: 0.0,
        };
        let mut clock = PeriodClock::new(period);
        // A run that starts at step 0 starts on the boundary of period 0; a resumed one on the
        // first boundary after its resume step.
        clock.observe(here);
        let beat_start = m.shape_beat as f64 * period;
        let next_shape = if m.shape_phases == 0 {
            0
        } else {
            // The first phase not yet passed.
            (((now - beat_start) / period * m.shape_phases as f64)
                .ceil()
                .max(0.0)) as u64
        };
        Some(Self {
            plan: m,
            scales,
            has_particle,
            last: here,
            clock,
            start_center: has_particle.then_some(here.center),
            hydrodynamic_work: 0.0,
            periods: Vec::new(),
            layers,
            next_shape,
            planes,
            plane_period: (now / period).floor() as u64 + 1,
            tracers,
            size,
            periodic: plan.layout.periodic,
            samples: SampleCounts::default(),
        })
    }

    pub fn scales(&self) -> Scales {
        self.scales
    }

    pub fn plan(&self) -> &MeasurementPlan {
        &self.plan
    }

    /// Whether the step just taken is due for a velocity sample (plane averages, tracers).
    pub fn wants_fields(&self, step: u64) -> bool {
        self.plan.fields_every > 0 && step.is_multiple_of(self.plan.fields_every)
    }

    /// The tracers of each seeded plane.
    pub fn tracers(&self) -> &[Vec<[f64; 3]>] {
        &self.tracers
    }

    /// The velocity samples taken so far.
    pub fn samples(&self) -> SampleCounts {
        self.samples
    }

    /// The periods measured so far.
    pub fn periods(&self) -> &[PeriodRecord] {
        &self.periods
    }

    /// Takes the measurements of the step that brought the run to `step`.
    pub fn after_step(&mut self, step: u64, solids: &SolidStage) -> StepRecords {
        let mut out = StepRecords::default();
        let now = step as f64;
        let particle = solids.particle_states().first().copied();
        let center = particle.map(|p| p.center).unwrap_or(DVec3::ZERO);
        if let Some(p) = particle {
            // The fluid force of the step was held over it: its work is that force on the
            // step's displacement.
            self.hydrodynamic_work += p.hydrodynamic_force.dot(center - self.last.center);
        }
        let here = Instant {
            time: now,
            center,
            actuation_work: solids.actuation_work().iter().sum(),
            hydrodynamic_work: self.hydrodynamic_work,
        };
        let t = self.scales.period;
        let k = (now / t).floor() as u64;
        let ended = (k as f64) * t > self.last.time;
        if let Some((k, start, end)) = self.clock.observe(here) {
            let record = self.period_record(k, &start, &end);
            self.periods.push(record);
            out.periods.push(record);
        }
        if ended {
            out.planes = self.close_planes(k);
        }
        self.last = here;
        if let Some(shape) = self.shape_due(now, solids) {
            out.shapes.push(shape);
        }
        out
    }

    fn period_record(&self, k: u64, start: &Instant, end: &Instant) -> PeriodRecord {
        let s = &self.scales;
        let dt = end.time - start.time;
        let velocity = (end.center - start.center) / dt;
        let norm = s.radius * s.sperm_number.powi(4) / s.viscosity;
        let actuation_work = end.actuation_work - start.actuation_work;
        let drag_work = if self.has_particle {
            6.0 * std::f64::consts::PI
                * s.density
                * s.viscosity
                * s.radius
                * velocity.length_squared()
                * dt
        } else {
            0.0
        };
        PeriodRecord {
            index: k,
            end_time: end.time,
            center: end.center.to_array(),
            height: 0.5 * (start.center.y + end.center.y),
            velocity: velocity.to_array(),
            normalised_velocity: (velocity * norm).to_array(),
            actuation_work,
            hydrodynamic_work: end.hydrodynamic_work - start.hydrodynamic_work,
            drag_work,
            efficiency: if actuation_work != 0.0 {
                drag_work / actuation_work
            } else {
                0.0
            },
        }
    }

    fn shape_due(&mut self, now: f64, solids: &SolidStage) -> Option<ShapeRecord> {
        let phases = self.plan.shape_phases;
        if phases == 0 || self.next_shape >= phases {
            return None;
        }
        let t = self.scales.period;
        let due = (self.plan.shape_beat as f64 + self.next_shape as f64 / phases as f64) * t;
        if now < due {
            return None;
        }
        self.next_shape += 1;
        let mut centerlines = Vec::new();
        for (c, (layer, n)) in solids.cilia().iter().zip(&self.layers) {
            let mut sum = vec![DVec3::ZERO; *n];
            let mut count = vec![0usize; *n];
            for (x, &l) in c.network.positions().iter().zip(layer) {
                sum[l] += *x;
                count[l] += 1;
            }
            for (s, k) in sum.iter().zip(&count) {
                centerlines.extend((*s / (*k).max(1) as f64).to_array());
            }
        }
        Some(ShapeRecord {
            time: now,
            phase: (now / t - self.plan.shape_beat as f64).rem_euclid(1.0),
            centerlines,
        })
    }

    /// Adds a velocity sample to the plane sums of the current period.
    pub fn sample_planes(&mut self, fields: &Fields, layout: &Layout, solid: &[bool]) {
        self.samples.planes += 1;
        let size = self.size;
        for p in &mut self.planes {
            let (a, b) = in_plane_axes(p.plan.normal);
            // The plane lies between two layers of cell centres (at i + 1/2): weigh both.
            let s = p.plan.at - 0.5;
            let n = size[p.plan.normal];
            let (lo, hi, w) = if self.periodic[p.plan.normal] {
                let lo = (s.floor() as i64).rem_euclid(n as i64) as usize;
                (lo, (lo + 1) % n, s - s.floor())
            } else {
                // The scene keeps a walled plane between the first and last cell centres.
                let lo = (s.floor().max(0.0) as usize).min(n - 1);
                (lo, (lo + 1).min(n - 1), (s - lo as f64).clamp(0.0, 1.0))
            };
            for j in 0..p.extent[1] {
                for i in 0..p.extent[0] {
                    let mut sum = [0.0; 3];
                    let mut weight = 0.0;
                    for (layer, wl) in [(lo, 1.0 - w), (hi, w)] {
                        if wl == 0.0 {
                            continue;
                        }
                        let mut ijk = [0; 3];
                        ijk[p.plan.normal] = layer;
                        ijk[a] = i;
                        ijk[b] = j;
                        let c = layout.cell_of(ijk);
                        if solid[c] {
                            continue;
                        }
                        for d in 0..3 {
                            sum[d] += wl * fields.velocity[c][d];
                        }
                        weight += wl;
                    }
                    if weight > 0.0 {
                        let cell = j * p.extent[0] + i;
                        for d in 0..3 {
                            p.velocity[cell][d] += sum[d] / weight;
                        }
                        p.samples[cell] += 1.0;
                    }
                }
            }
        }
    }

    /// Advects the tracers through a velocity sample over the `fields_every` steps since the last
    /// one (midpoint rule in the sampled field).
    pub fn advect_tracers(&mut self, fields: &Fields, layout: &Layout, solid: &[bool]) {
        self.samples.tracers += 1;
        let dt = self.plan.fields_every as f64;
        for set in &mut self.tracers {
            advect(set, fields, layout, solid, dt);
        }
    }

    /// The plane averages of the period that just ended (period `k`), and fresh sums.
    fn close_planes(&mut self, k: u64) -> Vec<PlaneRecord> {
        let period = self.plane_period;
        self.plane_period = k + 1;
        let mut out = Vec::new();
        for (index, p) in self.planes.iter_mut().enumerate() {
            // A period whose start the run did not see (resumed mid-period) is not reported.
            if period == k && p.samples.iter().any(|s| *s > 0.0) {
                let velocity = p
                    .velocity
                    .iter()
                    .zip(&p.samples)
                    .flat_map(|(v, n)| v.map(|x| if *n > 0.0 { x / n } else { 0.0 }))
                    .collect();
                out.push(PlaneRecord {
                    plane: index,
                    period: k,
                    velocity,
                    samples: p.samples.clone(),
                });
            }
            p.velocity.iter_mut().for_each(|v| *v = [0.0; 3]);
            p.samples.iter_mut().for_each(|s| *s = 0.0);
        }
        out
    }

    /// The averages over the periods after the transient.
    pub fn summary(&self) -> Summary {
        let after: Vec<&PeriodRecord> = self
            .periods
            .iter()
            .filter(|p| p.index > self.plan.transient_periods)
            .collect();
        let n = after.len() as f64;
        let mean3 = |f: fn(&PeriodRecord) -> [f64; 3]| {
            let mut s = [0.0; 3];
            for p in &after {
                let v = f(p);
                for d in 0..3 {
                    s[d] += v[d] / n;
                }
            }
            if after.is_empty() { [0.0; 3] } else { s }
        };
        let mean = |f: fn(&PeriodRecord) -> f64| {
            if after.is_empty() {
                0.0
            } else {
                after.iter().map(|p| f(p)).sum::<f64>() / n
            }
        };
        let displacement = match (self.start_center, self.periods.last()) {
            (Some(start), Some(last)) => (DVec3::from_array(last.center) - start).to_array(),
            _ => [0.0; 3],
        };
        Summary {
            periods_measured: self.periods.len() as u64,
            periods_averaged: after.len() as u64,
            mean_velocity: mean3(|p| p.velocity),
            mean_normalised_velocity: mean3(|p| p.normalised_velocity),
            mean_height: mean(|p| p.height),
            mean_actuation_work: mean(|p| p.actuation_work),
            mean_efficiency: mean(|p| p.efficiency),
            displacement,
        }
    }
}

/// Moves massless tracers through a velocity field held for `dt` steps, by the midpoint rule.
pub fn advect(tracers: &mut [[f64; 3]], fields: &Fields, layout: &Layout, solid: &[bool], dt: f64) {
    let (size, periodic) = (layout.size, layout.periodic);
    for x in tracers.iter_mut() {
        let u0 = interpolate(fields, layout, solid, size, periodic, *x);
        let mid = wrap(size, periodic, add(*x, u0, 0.5 * dt));
        let u1 = interpolate(fields, layout, solid, size, periodic, mid);
        *x = wrap(size, periodic, add(*x, u1, dt));
    }
}

fn add(x: [f64; 3], u: [f64; 3], dt: f64) -> [f64; 3] {
    [x[0] + u[0] * dt, x[1] + u[1] * dt, x[2] + u[2] * dt]
}

/// A position brought back into the box: periodic axes wrap, walled ones are held between the
/// first and last cell centres (a tracer cannot leave through a wall).
fn wrap(size: [usize; 3], periodic: [bool; 3], mut x: [f64; 3]) -> [f64; 3] {
    for a in 0..3 {
        let n = size[a] as f64;
        x[a] = if periodic[a] {
            x[a].rem_euclid(n)
        } else {
            x[a].clamp(0.5, n - 0.5)
        };
    }
    x
}

/// The fluid velocity at `x` by trilinear interpolation between the cell centres around it;
/// solid cells (walls, bodies) count as at rest.
pub fn interpolate(
    fields: &Fields,
    layout: &Layout,
    solid: &[bool],
    size: [usize; 3],
    periodic: [bool; 3],
    x: [f64; 3],
) -> [f64; 3] {
    let mut lo = [0usize; 3];
    let mut hi = [0usize; 3];
    let mut w = [0.0; 3];
    for a in 0..3 {
        let n = size[a];
        let s = x[a] - 0.5;
        let f = s.floor();
        w[a] = s - f;
        if periodic[a] {
            let i = (f as i64).rem_euclid(n as i64) as usize;
            lo[a] = i;
            hi[a] = (i + 1) % n;
        } else {
            let i = (f.max(0.0) as usize).min(n - 1);
            lo[a] = i;
            hi[a] = (i + 1).min(n - 1);
            if f < 0.0 {
                w[a] = 0.0;
            }
        }
    }
    let mut u = [0.0; 3];
    for corner in 0..8 {
        let pick = |a: usize| corner >> a & 1 == 1;
        let mut weight = 1.0;
        let mut ijk = [0; 3];
        for a in 0..3 {
            if pick(a) {
                weight *= w[a];
                ijk[a] = hi[a];
            } else {
                weight *= 1.0 - w[a];
                ijk[a] = lo[a];
            }
        }
        if weight == 0.0 {
            continue;
        }
        let c = layout.cell_of(ijk);
        if solid[c] {
            continue;
        }
        for d in 0..3 {
            u[d] += weight * fields.velocity[c][d];
        }
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(layout: &Layout, u: [f64; 3]) -> Fields {
        let n = layout.grid.cells();
        Fields {
            density: vec![1.0; n],
            velocity: vec![u; n],
        }
    }

    /// In a uniform flow every tracer moves with it: u dt per sample, exactly (the interpolation
    /// of a uniform field is uniform), wrapping through the periodic faces; a tracer cannot pass
    /// a wall.
    #[test]
    fn tracers_in_a_uniform_flow_move_with_it() {
        let size = [10, 12, 8];
        let layout = Layout::new(size, [true, false, true], [[[0.0; 3]; 2]; 3]);
        let u = [0.03, 0.0, -0.02];
        let f = uniform(&layout, u);
        let solid = vec![false; layout.grid.cells()];
        let start = [[1.0, 6.0, 2.0], [9.5, 3.25, 0.75]];
        let mut x = start;
        for _ in 0..40 {
            advect(&mut x, &f, &layout, &solid, 5.0);
        }
        for (a, b) in x.iter().zip(&start) {
            for d in 0..3 {
                let expected = (b[d] + u[d] * 200.0).rem_euclid(size[d] as f64);
                assert!((a[d] - expected).abs() < 1e-9, "{a:?} against {expected}");
            }
        }
        let mut up = [[5.0, 11.0, 4.0]];
        advect(
            &mut up,
            &uniform(&layout, [0.0, 0.1, 0.0]),
            &layout,
            &solid,
            50.0,
        );
        assert_eq!(
            up[0][1], 11.5,
            "held at the last cell centre below the wall"
        );
    }

    /// Period averaging of x(t) = x0 + v t + A sin(2 pi t / T), sampled at whole steps with T
    /// not a whole number of steps, returns the drift v in every period: the oscillation
    /// cancels between the ends of a period, up to the error of interpolating it linearly between
    /// steps, at most A omega^2 / 8 at each end, so |error| <= A omega^2 / (4 T) per period.
    #[test]
    fn period_averaging_returns_the_drift_of_an_oscillating_trajectory() {
        let (period, v, amp) = (97.3_f64, [1e-3, -4e-4, 0.0], [1.0, 0.5, 2.0]);
        let omega = std::f64::consts::TAU / period;
        let samples: Vec<(f64, [f64; 3])> = (0..2000)
            .map(|n| {
                let t = n as f64;
                let x = [0, 1, 2].map(|d| 3.0 + v[d] * t + amp[d] * (omega * t).sin());
                (t, x)
            })
            .collect();
        let periods = PeriodClock::period_velocities(period, &samples);
        assert_eq!(
            periods.len(),
            (1999.0 / period) as usize,
            "every whole period"
        );
        assert_eq!(periods[0].0, 1);
        for (k, u) in &periods {
            for d in 0..3 {
                let bound = amp[d] * omega * omega / (4.0 * period) + 1e-12;
                assert!(
                    (u[d] - v[d]).abs() <= bound,
                    "period {k}, axis {d}: {} vs {}",
                    u[d],
                    v[d]
                );
            }
        }
        // A clock started mid-period (a resumed run) reports only periods it saw whole.
        let late = PeriodClock::period_velocities(period, &samples[150..]);
        assert_eq!(late[0].0, 3, "period 2 started before the first sample");
    }

    /// Trilinear interpolation reproduces a linear field exactly (its defining property), here
    /// u_x = y between cell centres, away from the walls.
    #[test]
    fn interpolation_is_exact_for_a_linear_field() {
        let size = [8, 10, 6];
        let periodic = [true, false, true];
        let layout = Layout::new(size, periodic, [[[0.0; 3]; 2]; 3]);
        let n = layout.grid.cells();
        let mut f = uniform(&layout, [0.0; 3]);
        for c in 0..n {
            f.velocity[c] = [layout.position(c)[1], 0.0, 0.0];
        }
        let solid = vec![false; n];
        for x in [[3.2, 4.7, 2.9], [7.9, 1.5, 5.99], [0.1, 8.5, 0.0]] {
            let u = interpolate(&f, &layout, &solid, size, periodic, x);
            assert!((u[0] - x[1]).abs() < 1e-12, "{x:?}: {u:?}");
        }
    }
}
