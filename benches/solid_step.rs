//! Criterion bench of the solid stage of one fluid step for the deposition scene (experiment D):
//! four cilia (L = 40, b = 4, 2 x 2 at spacing 30) and one shell particle (R = 10) between them,
//! with the planned Verlet substeps, tip actuation (Sp = 3, A = 1), Morse contact through the
//! cell list and the wall contact. Fluid forces enter as a fixed per-node buffer, as the stepper
//! hands them over. It measures time only and asserts nothing; the physics is in tests/solid_*.rs.
//!
//! Needs `[[bench]] name = "solid_step" harness = false` in Cargo.toml.

use ciliasim::solid::{
    CellList, ChannelWalls, Cilium, CiliumSpec, MorseContact, ShellParticle, ShellSpec,
    SpringNetwork, SquarePattern, TipActuation, VERLET_SAFETY, build_cilia_array, build_shell,
    substeps_for_stability,
};
use ciliasim::units::BeamProperties;
use criterion::{Criterion, criterion_group, criterion_main};
use glam::DVec3;
use rayon::prelude::*;

/// The solid state of the deposition scene and the scratch buffers one fluid step needs.
struct DepositionSolids {
    cilia: Vec<Cilium>,
    particle: ShellParticle,
    actuation: TipActuation,
    contact: MorseContact,
    walls: ChannelWalls,
    cells: CellList,
    substeps: usize,
    /// Fluid forces per body and node, held through the fluid step.
    fluid: Vec<Vec<DVec3>>,
    /// External force per body and node for the current substep.
    external: Vec<Vec<DVec3>>,
    cilium_points: Vec<DVec3>,
    cilium_forces: Vec<DVec3>,
    particle_points: Vec<DVec3>,
    particle_forces: Vec<DVec3>,
    time: f64,
}

impl DepositionSolids {
    fn new() -> Self {
        let spec = CiliumSpec::default();
        let pattern = SquarePattern {
            count: [2, 2],
            spacing: 30.0,
            origin: [15.0, 0.0, 15.0],
        };
        let cilia = build_cilia_array(&spec, &pattern).expect("cilia build");
        // Low between the cilia, where contact can happen once they beat.
        let particle =
            build_shell(&ShellSpec::default(), DVec3::new(30.0, 30.0, 30.0)).expect("shell builds");
        let beam = BeamProperties {
            youngs_modulus: 1.0,
            width: 4.0,
            length: 40.0,
        };
        let actuation = TipActuation::from_dimensionless(3.0, 1.0, &beam, 1.0 / 6.0, 1.0, DVec3::X)
            .expect("actuation");
        let mut networks: Vec<&SpringNetwork> = cilia.iter().map(|c| &c.network).collect();
        networks.push(&particle.network);
        let plan = substeps_for_stability(&networks, VERLET_SAFETY, None).expect("plan");
        let contact = MorseContact::default();
        let cells =
            CellList::new([60.0, 100.0, 60.0], [true, false, true], contact.r0).expect("cells");
        let sizes: Vec<usize> = networks.iter().map(|n| n.node_count()).collect();
        // A small stand-in for the fluid drag so that the force path is exercised.
        let fluid = sizes
            .iter()
            .map(|&n| vec![DVec3::new(1e-6, 0.0, -1e-6); n])
            .collect();
        let external = sizes.iter().map(|&n| vec![DVec3::ZERO; n]).collect();
        let mut solids = Self {
            cilia,
            particle,
            actuation,
            contact,
            walls: ChannelWalls {
                bottom: 0.0,
                top: 100.0,
            },
            cells,
            substeps: plan.substeps,
            fluid,
            external,
            cilium_points: Vec::new(),
            cilium_forces: Vec::new(),
            particle_points: Vec::new(),
            particle_forces: Vec::new(),
            time: 0.0,
        };
        solids.external_forces(0.0);
        for (i, c) in solids.cilia.iter_mut().enumerate() {
            c.network
                .refresh_forces(Some(&solids.external[i]))
                .expect("forces");
        }
        let last = solids.cilia.len();
        solids
            .particle
            .network
            .refresh_forces(Some(&solids.external[last]))
            .expect("forces");
        solids
    }

    /// Fluid + actuation + contact at the current positions and time `t`.
    fn external_forces(&mut self, t: f64) {
        let nc = self.cilia.len();
        for (ext, fluid) in self.external.iter_mut().zip(&self.fluid) {
            ext.copy_from_slice(fluid);
        }
        for (c, ext) in self.cilia.iter().zip(&mut self.external) {
            self.actuation.add_tip_forces(t, &c.tip_nodes, ext);
        }
        self.cilium_points.clear();
        for c in &self.cilia {
            let x = c.network.positions();
            self.cilium_points
                .extend(c.surface.nodes().iter().map(|&i| x[i as usize]));
        }
        let px = self.particle.network.positions();
        self.particle_points.clear();
        self.particle_points
            .extend(self.particle.outer_nodes().map(|i| px[i]));
        self.cilium_forces.clear();
        self.cilium_forces
            .resize(self.cilium_points.len(), DVec3::ZERO);
        self.particle_forces.clear();
        self.particle_forces
            .resize(self.particle_points.len(), DVec3::ZERO);
        self.contact
            .add_pair_forces(
                &mut self.cells,
                &self.particle_points,
                &self.cilium_points,
                &mut self.particle_forces,
                &mut self.cilium_forces,
            )
            .expect("contact buffers match");
        self.contact.add_wall_forces(
            &self.walls,
            &self.particle_points,
            &mut self.particle_forces,
        );
        let mut k = 0;
        for (c, ext) in self.cilia.iter().zip(&mut self.external) {
            for &i in c.surface.nodes() {
                ext[i as usize] += self.cilium_forces[k];
                k += 1;
            }
        }
        for (i, f) in self.particle.outer_nodes().zip(&self.particle_forces) {
            self.external[nc][i] += *f;
        }
    }

    /// One fluid step of solid substeps; bodies are stepped in parallel when `parallel`.
    fn fluid_step(&mut self, parallel: bool) {
        let dt = 1.0 / self.substeps as f64;
        for s in 0..self.substeps {
            self.for_each_body(parallel, |n, _| n.kick_drift(dt));
            let t = self.time + (s + 1) as f64 * dt;
            self.external_forces(t);
            let external = std::mem::take(&mut self.external);
            self.for_each_body(parallel, |n, i| {
                n.force_kick(dt, &external[i]).expect("stable")
            });
            self.external = external;
        }
        self.time += 1.0;
    }

    fn for_each_body(&mut self, parallel: bool, f: impl Fn(&mut SpringNetwork, usize) + Sync) {
        let mut bodies: Vec<&mut SpringNetwork> =
            self.cilia.iter_mut().map(|c| &mut c.network).collect();
        bodies.push(&mut self.particle.network);
        if parallel {
            bodies
                .into_par_iter()
                .enumerate()
                .for_each(|(i, n)| f(n, i));
        } else {
            bodies.into_iter().enumerate().for_each(|(i, n)| f(n, i));
        }
    }
}

fn solid_step(c: &mut Criterion) {
    let mut solids = DepositionSolids::new();
    println!(
        "deposition solids: {} substeps per fluid step, {} nodes, {} springs",
        solids.substeps,
        solids
            .cilia
            .iter()
            .map(|c| c.network.node_count())
            .sum::<usize>()
            + solids.particle.network.node_count(),
        solids
            .cilia
            .iter()
            .map(|c| c.network.spring_count())
            .sum::<usize>()
            + solids.particle.network.spring_count(),
    );
    // Let the cilia start beating so that the measured state is not the symmetric rest state.
    for _ in 0..200 {
        solids.fluid_step(false);
    }
    c.bench_function("deposition solids, one fluid step, serial", |b| {
        b.iter(|| solids.fluid_step(false))
    });
    c.bench_function(
        "deposition solids, one fluid step, rayon over bodies",
        |b| b.iter(|| solids.fluid_step(true)),
    );
}

criterion_group!(benches, solid_step);
criterion_main!(benches);
