//! Criterion bench of the solid stage of one fluid step for the deposition scene (experiment D):
//! four cilia (L = 40, b = 4, 2 x 2 at spacing 30) and one shell particle (R = 10) between them,
//! with the planned Verlet substeps, tip actuation (Sp = 3, A = 1), Morse contact through the
//! cell list and the wall contact. Fluid forces enter as a fixed per-node buffer, as the stepper
//! hands them over. It measures time only and asserts nothing; the physics is in tests/solid_*.rs.
//!
//! Needs `[[bench]] name = "solid_step" harness = false` in Cargo.toml.

use ciliasim::solid::{
    Cilium, CiliumSpec, MorseContact, ParticleContact, ShellParticle, ShellSpec, SpringNetwork,
    SquarePattern, TipActuation, VERLET_SAFETY, build_cilia_array, build_shell,
    substeps_for_stability,
};
use ciliasim::units::BeamProperties;
use criterion::{Criterion, criterion_group, criterion_main};
use glam::DVec3;
use rayon::prelude::*;

/// The solid state of the deposition scene and the buffers one fluid step needs.
struct DepositionSolids {
    cilia: Vec<Cilium>,
    particle: ShellParticle,
    actuation: TipActuation,
    contact: ParticleContact,
    substeps: usize,
    /// Fluid forces per body and node (cilia first, the particle last), held through the step.
    fluid: Vec<Vec<DVec3>>,
    /// External force per body and node for the current substep.
    external: Vec<Vec<DVec3>>,
    time: f64,
}

impl DepositionSolids {
    fn new() -> Self {
        let pattern = SquarePattern {
            count: [2, 2],
            spacing: 30.0,
            origin: [15.0, 0.0, 15.0],
        };
        let cilia = build_cilia_array(&CiliumSpec::default(), &pattern).expect("cilia build");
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
        let contact = ParticleContact::new(
            MorseContact::default(),
            [60.0, 100.0, 60.0],
            [true, false, true],
        )
        .expect("contact");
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
            substeps: plan.substeps,
            fluid,
            external,
            time: 0.0,
        };
        solids.external_forces(0.0);
        let external = std::mem::take(&mut solids.external);
        solids.for_each_body(false, |n, i| {
            n.refresh_forces(Some(&external[i])).expect("forces")
        });
        solids.external = external;
        solids
    }

    /// Fluid + actuation + contact at the current positions and time `t`.
    fn external_forces(&mut self, t: f64) {
        for (ext, fluid) in self.external.iter_mut().zip(&self.fluid) {
            ext.copy_from_slice(fluid);
        }
        for (c, ext) in self.cilia.iter().zip(&mut self.external) {
            self.actuation.add_tip_forces(t, &c.tip_nodes, ext);
        }
        let (cilia_ext, particle_ext) = self.external.split_at_mut(self.cilia.len());
        self.contact
            .add_forces(&self.particle, &self.cilia, &mut particle_ext[0], cilia_ext)
            .expect("contact buffers match");
    }

    /// One fluid step of solid substeps; bodies are stepped in parallel when `parallel`.
    fn fluid_step(&mut self, parallel: bool) {
        let dt = 1.0 / self.substeps as f64;
        for s in 0..self.substeps {
            self.for_each_body(parallel, |n, _| n.kick_drift(dt));
            self.external_forces(self.time + (s + 1) as f64 * dt);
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
    let nodes: usize = solids
        .cilia
        .iter()
        .map(|c| c.network.node_count())
        .sum::<usize>()
        + solids.particle.network.node_count();
    let springs: usize = solids
        .cilia
        .iter()
        .map(|c| c.network.spring_count())
        .sum::<usize>()
        + solids.particle.network.spring_count();
    println!(
        "deposition solids: {} substeps per fluid step, {nodes} nodes, {springs} springs",
        solids.substeps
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
    c.bench_function("deposition contact search and forces, one substep", |b| {
        b.iter(|| solids.external_forces(solids.time))
    });
}

criterion_group!(benches, solid_step);
criterion_main!(benches);
