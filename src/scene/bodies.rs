//! The lattice-spring bodies of a scene (cilia, actuation, particles, contact), checked and turned
//! into the specs the `solid` builders take. Part of [`super::plan`].
//!
//! Each value is checked with its own key (`cilia.tilt_deg`, `particle[1].center`; the cilia and
//! actuation sections in `cilia.rs`); then the counts of nodes and springs are bounded with
//! checked arithmetic and their memory estimated;
//! then one body of each kind is built as a probe, through the builders the run uses, so that a
//! spec they would refuse is refused here, and the Verlet substep count is derived from the
//! probes exactly as the solid stage derives it (and bounded by `MAX_SUBSTEPS`). The probes are
//! dropped: the run builds its own bodies.

use super::cilia::{plan_actuation, plan_cilia};
use super::limits::{Bound, Check, MAX_COORDINATE, MIN_BODY_SPACING, MemoryEstimate};
use super::{SceneError, SceneSource};
use crate::solid::verlet::MAX_SUBSTEPS;
use crate::solid::{
    CellList, CiliumSpec, MorseContact, ShellSpec, SolidError, SpringNetwork, SquarePattern,
    TipActuation, VERLET_SAFETY, build_cilium, build_shell, stability_time_step,
    substeps_for_stability,
};
use glam::DVec3;

/// The bodies of a run.
#[derive(Clone, Debug)]
pub struct BodiesPlan {
    pub cilia: Option<(CiliumSpec, SquarePattern)>,
    pub actuation: Option<TipActuation>,
    /// The sperm number of the actuation, with the bending stiffness the scene converts by.
    pub sperm_number: Option<f64>,
    pub particles: Vec<ParticlePlan>,
    pub contact: MorseContact,
    /// Verlet substeps per fluid step fixed by the scene; `None` derives them from stability.
    pub substeps: Option<usize>,
    /// Whether the bodies and the fluid are coupled (otherwise the bodies move as in vacuum).
    pub coupled: bool,
    /// Steps between body records; 0 for none.
    pub record_every: u64,
    /// Every n-th node position is recorded; 0 for none.
    pub node_stride: usize,
    /// Gravity on the free particles, when the scene has a `[gravity]`.
    pub gravity: Option<super::gravity::GravityPlan>,
}

/// How a particle moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ParticleMotion {
    /// Moved by the fluid, contact and its own springs.
    Free,
    /// Held in place: every node is clamped (a fixed obstacle that still reports its drag).
    Fixed,
    /// Translated rigidly at this velocity, whatever the forces (a towed particle).
    Prescribed([f64; 3]),
}

/// One particle of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParticlePlan {
    pub spec: ShellSpec,
    /// Centre at the start.
    pub center: [f64; 3],
    pub motion: ParticleMotion,
}

impl BodiesPlan {
    /// The actuation period in LB steps, when the cilia are driven.
    pub fn period(&self) -> Option<f64> {
        self.actuation.map(|a| a.period()).filter(|p| p.is_finite())
    }
}

/// Smallest particle radius: a shell smaller than a lattice cell cannot be resolved by the fluid.
pub const MIN_PARTICLE_RADIUS: f64 = 1.0;

/// Mean edge of the geodesic sphere of radius 1 at each subdivision level 0 to 6, as built by
/// `solid::shell::geodesic_sphere` (a test checks it against `shell::unit_mean_edge`): the
/// icosahedron's 1.051, then towards 1.209 / 2^s as the projection onto the sphere stretches the
/// halved edges. A table, so that checking a scene builds no sphere.
const UNIT_MEAN_EDGE: [f64; 7] = [
    1.051_462, 0.582_284, 0.299_332, 0.150_730, 0.075_499, 0.037_766, 0.018_885,
];

/// The finest subdivision level whose mean edge at `radius` is at least [`MIN_BODY_SPACING`]
/// cells (between 0 and 6).
pub fn finest_subdivisions(radius: f64) -> u32 {
    (0..=6u32)
        .rev()
        .find(|&s| UNIT_MEAN_EDGE[s as usize] * radius >= MIN_BODY_SPACING)
        .unwrap_or(0)
}

/// Nodes and springs of a shell of `subdivisions`: two spheres of n = 10 4^s + 2 nodes, each of
/// whose 3n - 6 edges carries two surface springs and two diagonals, plus n normal springs.
fn shell_counts(subdivisions: u32) -> (u64, u64) {
    let n = 10 * 4u64.pow(subdivisions.min(6)) + 2;
    (2 * n, 4 * (3 * n - 6) + n)
}

/// One particle, checked: its spec, its place in the box and its motion.
fn plan_particle(
    check: &Check,
    n: usize,
    p: &super::ParticleConfig,
    size: [usize; 3],
    periodic: [bool; 3],
    max_speed: f64,
) -> Result<ParticlePlan, SceneError> {
    let key = |k: &str| format!("particle[{n}].{k}");
    let d = ShellSpec::default();
    let positive = |k: &str, v: f64, what: &str| {
        check.number(
            &key(k),
            v,
            Bound::Open(0.0),
            Bound::None,
            &format!("a positive, finite {what}"),
        )
    };
    let radius = check.number(
        &key("radius"),
        p.radius.unwrap_or(d.radius),
        Bound::Closed(MIN_PARTICLE_RADIUS),
        Bound::Closed(MAX_COORDINATE),
        &format!(
            "a finite radius of at least {MIN_PARTICLE_RADIUS}: a shell smaller than a lattice cell \
             cannot be resolved by the fluid"
        ),
    )?;
    let thickness = match p.thickness.or(d.thickness) {
        None => None,
        Some(h) => Some(check.number(
            &key("thickness"),
            h,
            Bound::Open(0.0),
            Bound::Open(radius),
            &format!("a positive gap between the two spheres, below the radius {radius}"),
        )?),
    };
    let spec = ShellSpec {
        radius,
        thickness,
        shell_modulus: positive(
            "shell_modulus",
            p.shell_modulus.unwrap_or(d.shell_modulus),
            "shell modulus",
        )?,
        density: positive("density", p.density.unwrap_or(d.density), "density")?,
        subdivisions: p.subdivisions.unwrap_or_else(|| {
            crate::solid::shell::subdivisions_for_radius(p.radius.unwrap_or(d.radius))
        }),
    };
    if spec.subdivisions > 6 {
        return Err(check.invalid(
            key("subdivisions"),
            spec.subdivisions,
            "at most 6 (40962 nodes a sphere)",
        ));
    }
    let finest = finest_subdivisions(radius);
    if spec.subdivisions > finest {
        return Err(check.invalid(
            key("subdivisions"),
            spec.subdivisions,
            format!(
                "at most {finest} at radius {radius}: the mean edge would be {:.3} cells, below the \
                 {MIN_BODY_SPACING} cells a body's springs may be (the fluid resolves nothing finer, \
                 and the solid's substeps grow as the edges shrink)",
                UNIT_MEAN_EDGE[spec.subdivisions as usize] * radius
            ),
        ));
    }
    let center = check.position(&key("center"), p.center)?;
    for a in 0..3 {
        let l = size[a] as f64;
        let c = center[a];
        let axis = ["x", "y", "z"][a];
        if periodic[a] {
            if !(0.0..l).contains(&c) {
                return Err(check.invalid(
                    key("center"),
                    format!("{center:?}"),
                    format!(
                        "a centre inside the box, 0 <= {axis} < {l} (a position outside a periodic axis is \
                         the same as its image inside: give that)"
                    ),
                ));
            }
            if 2.0 * radius >= l {
                return Err(check.invalid(
                    key("radius"),
                    format!("{radius:?}"),
                    format!(
                        "a diameter below the periodic length {l} along {axis}: the particle would overlap \
                         its own image"
                    ),
                ));
            }
        } else if c - radius <= 0.0 || c + radius >= l {
            return Err(check.invalid(
                key("center"),
                format!("{center:?}"),
                format!(
                    "a centre at least one radius ({radius}) from both walls {axis} = 0 and {axis} = {l}"
                ),
            ));
        }
    }
    let motion = match (p.motion.as_deref(), p.velocity) {
        (None | Some("free"), None) => ParticleMotion::Free,
        (Some("fixed"), None) => ParticleMotion::Fixed,
        (Some("prescribed"), Some(v))
            if v.iter().all(|c| c.is_finite()) && DVec3::from_array(v).length() < max_speed =>
        {
            ParticleMotion::Prescribed(v)
        }
        (Some("prescribed"), v) => {
            return Err(check.invalid(
                key("velocity"),
                format!("{v:?}"),
                format!(
                    "a finite velocity [vx, vy, vz] for motion = \"prescribed\", slower than \
                     run.max_speed = {max_speed}"
                ),
            ));
        }
        (m @ (None | Some("free") | Some("fixed")), Some(v)) => {
            return Err(check.invalid(
                key("velocity"),
                format!("{v:?} with motion = {m:?}"),
                "a velocity only with motion = \"prescribed\"",
            ));
        }
        (Some(other), _) => {
            return Err(check.invalid(
                key("motion"),
                format!("\"{other}\""),
                "\"free\", \"fixed\" or \"prescribed\" (with velocity = [vx, vy, vz])",
            ));
        }
    };
    Ok(ParticlePlan {
        spec,
        center,
        motion,
    })
}

/// Reads the body sections of a scene. `viscosity` and `density` are the fluid's (for the sperm
/// number); `size` and `periodic` are the box's; `max_speed` is run.max_speed, which bounds a
/// prescribed particle velocity as it bounds every surface speed. `memory` is the estimate so
/// far (fluid and links); the bodies' share is added and checked before any probe is built.
#[expect(
    clippy::too_many_arguments,
    reason = "the fluid and box values the body checks need, passed plainly"
)]
pub(super) fn plan_bodies(
    src: &SceneSource,
    check: &Check,
    size: [usize; 3],
    periodic: [bool; 3],
    viscosity: f64,
    density: f64,
    max_speed: f64,
    memory: MemoryEstimate,
) -> Result<Option<(BodiesPlan, MemoryEstimate)>, SceneError> {
    let s = &src.scene;
    if s.actuation.is_some() && s.cilia.is_none() {
        return Err(check.invalid(
            "actuation",
            "present",
            "an [actuation] needs a [cilia] section to drive",
        ));
    }
    if s.cilia.is_none() && s.particles.is_empty() {
        return Ok(None);
    }
    if periodic[1] && s.cilia.is_some() {
        return Err(check.invalid(
            "domain.periodic",
            "\"y\"",
            "cilia stand on the wall at y = 0: remove \"y\" from domain.periodic",
        ));
    }

    let cilia = match &s.cilia {
        None => None,
        Some(c) => Some(plan_cilia(check, c, size, periodic)?),
    };
    let actuation = match (&s.actuation, &cilia) {
        // An actuation without cilia was refused above.
        (None, _) | (Some(_), None) => None,
        (Some(a), Some(c)) => Some(plan_actuation(check, a, &c.spec, viscosity, density)?),
    };
    let sperm_number = actuation.map(|(_, sp)| sp);
    let actuation = actuation.map(|(drive, _)| drive);
    let particles = s
        .particles
        .iter()
        .enumerate()
        .map(|(n, p)| plan_particle(check, n, p, size, periodic, max_speed))
        .collect::<Result<Vec<_>, _>>()?;

    let contact = s.contact.unwrap_or_default();
    let MorseContact { r0, epsilon, kappa } = contact;
    check.number(
        "contact.r0",
        r0,
        Bound::Open(0.0),
        Bound::Closed(MAX_COORDINATE),
        "a positive, finite range",
    )?;
    check.number(
        "contact.epsilon",
        epsilon,
        Bound::Closed(0.0),
        Bound::None,
        "a non-negative, finite strength",
    )?;
    check.number(
        "contact.kappa",
        kappa,
        Bound::Open(0.0),
        Bound::None,
        "a positive, finite width",
    )?;
    // The solid stage searches contacts only for particles with something to touch: cilia, or
    // walls (none when y is periodic). Its cell list then refuses a range above half a period.
    let lengths = size.map(|n| n as f64);
    let has_contact = !particles.is_empty() && (cilia.is_some() || !periodic[1]);
    if has_contact {
        CellList::check_cutoff(lengths, periodic, r0)
            .map_err(|e| check.invalid("contact.r0", format!("{r0:?}"), e.to_string()))?;
    }
    let substeps = match s.solid.substeps {
        None => None,
        Some(n) if n >= 1 && n <= MAX_SUBSTEPS as i64 => Some(n as usize),
        Some(n) => {
            return Err(check.invalid(
                "solid.substeps",
                n,
                format!(
                    "1 to {MAX_SUBSTEPS} substeps per fluid step (each is a pass over every spring and contact)"
                ),
            ));
        }
    };
    let every = check.steps(
        "output.bodies_every",
        s.output.bodies_every.unwrap_or(s.output.every),
        0,
    )?;
    let node_stride = usize::try_from(s.output.node_stride).map_err(|_| {
        check.invalid(
            "output.node_stride",
            s.output.node_stride,
            "0 (none) or a positive stride",
        )
    })?;

    // Counts and memory before any body is built.
    let mut nodes: u64 = 0;
    let mut springs: u64 = 0;
    let mut too_many = None;
    if let Some(c) = &cilia {
        let count = (c.pattern.count[0] as u64).checked_mul(c.pattern.count[1] as u64);
        match count.and_then(|k| Some((k.checked_mul(c.nodes)?, k.checked_mul(c.springs)?))) {
            Some((n, k)) => {
                nodes = n;
                springs = k;
            }
            None => too_many = Some("cilia.pattern.count"),
        }
    }
    for p in &particles {
        let (n, k) = shell_counts(p.spec.subdivisions);
        nodes = nodes.saturating_add(n);
        springs = springs.saturating_add(k);
    }
    let mut memory = memory.with_bodies(nodes, springs);
    if s.solid.coupled.unwrap_or(true) {
        let cells = size
            .iter()
            .fold(1u64, |a, &n| a.saturating_mul(n as u64 + 2));
        memory = memory.with_coupling(cells, nodes);
    }
    let key = too_many.unwrap_or(if cilia.is_some() {
        "cilia.pattern.count"
    } else {
        "particle"
    });
    super::plan::check_memory(
        check,
        key,
        &memory,
        "fewer cilia or particles, or fewer nodes per body (node_spacing, subdivisions)",
    )?;

    // Probes: one cilium (all are the same body, translated) and one particle per distinct spec
    // and motion, built by the run's own builders, and the substep count from them.
    let mut probes: Vec<Probe> = Vec::new();
    if let Some(c) = &cilia {
        let cilium = build_cilium(&c.spec, DVec3::from_array(c.pattern.origin))
            .map_err(|e| check.invalid("cilia", format!("{:?}", c.spec), e.to_string()))?;
        let s = &c.spec;
        probes.push(Probe {
            key: "cilia".into(),
            what: format!(
                "youngs_modulus = {:?}, density = {:?}, node_spacing = {:?}",
                s.youngs_modulus, s.density, s.node_spacing
            ),
            network: cilium.network,
        });
    }
    let mut seen: Vec<(ShellSpec, bool)> = Vec::new();
    for (n, p) in particles.iter().enumerate() {
        let anchored = p.motion != ParticleMotion::Free;
        if seen.contains(&(p.spec, anchored)) {
            continue;
        }
        seen.push((p.spec, anchored));
        let mut shell = build_shell(&p.spec, DVec3::from_array(p.center)).map_err(|e| {
            check.invalid(
                format!("particle[{n}]"),
                format!("{:?}", p.spec),
                e.to_string(),
            )
        })?;
        if anchored {
            shell.network.anchor_all();
        }
        let s = &p.spec;
        probes.push(Probe {
            key: format!("particle[{n}]"),
            what: format!(
                "shell_modulus = {:?}, density = {:?}, radius = {:?}, subdivisions = {}",
                s.shell_modulus, s.density, s.radius, s.subdivisions
            ),
            network: shell.network,
        });
    }
    let networks: Vec<&SpringNetwork> = probes.iter().map(|p| &p.network).collect();
    substeps_for_stability(&networks, VERLET_SAFETY, substeps).map_err(|e| match substeps {
        Some(n) => check.invalid("solid.substeps", n, solid_reason(&e)),
        None => {
            let stiffest = probes
                .iter()
                .min_by(|a, b| {
                    stability_time_step(&a.network).total_cmp(&stability_time_step(&b.network))
                })
                .expect("a scene with bodies has a probe");
            check.invalid(&stiffest.key, &stiffest.what, solid_reason(&e))
        }
    })?;

    Ok(Some((
        BodiesPlan {
            cilia: cilia.map(|c| (c.spec, c.pattern)),
            actuation,
            sperm_number,
            particles,
            contact,
            substeps,
            coupled: s.solid.coupled.unwrap_or(true),
            record_every: every,
            node_stride,
            // Checked by the planner once the bodies are known (`gravity.rs`).
            gravity: None,
        },
        memory,
    )))
}

/// One body built to check its spec and derive the substeps: the key it came from and what made
/// it as stiff as it is.
struct Probe {
    key: String,
    what: String,
    network: SpringNetwork,
}

fn solid_reason(e: &SolidError) -> String {
    match e {
        SolidError::InvalidSpec { reason, .. } => reason.clone(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_counted_nodes_and_springs_are_those_the_shell_builder_makes() {
        for subdivisions in 0..=3 {
            let spec = ShellSpec {
                subdivisions,
                ..ShellSpec::default()
            };
            let built = build_shell(&spec, DVec3::splat(20.0)).expect("builds");
            assert_eq!(
                shell_counts(subdivisions),
                (
                    built.network.node_count() as u64,
                    built.network.spring_count() as u64
                )
            );
        }
    }

    #[test]
    fn the_mean_edges_the_bound_uses_are_those_of_the_built_spheres() {
        for (level, &table) in UNIT_MEAN_EDGE.iter().enumerate() {
            let mean = crate::solid::shell::unit_mean_edge(level as u32);
            // The table keeps 6 decimals.
            assert!(
                (mean - table).abs() < 1e-6,
                "level {level}: mean edge {mean}, table {table}"
            );
        }
    }

    #[test]
    fn the_default_level_is_never_finer_than_the_finest_allowed() {
        let mut r = MIN_PARTICLE_RADIUS;
        while r < 1e4 {
            let default = crate::solid::shell::subdivisions_for_radius(r);
            assert!(
                default <= finest_subdivisions(r),
                "R = {r}: default {default}, finest {}",
                finest_subdivisions(r)
            );
            r *= 1.01;
        }
        // The thesis's R = 10 at 3 (edges of 1.51) and the accuracy study's R = 4 at 3 (0.60)
        // are allowed; R = 4 at 4 (0.30) is not.
        assert_eq!(finest_subdivisions(10.0), 4);
        assert_eq!(finest_subdivisions(4.0), 3);
        assert_eq!(finest_subdivisions(1.0), 1);
    }
}
