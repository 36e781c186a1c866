//! Contact: the repulsive Morse potential between particle and cilium nodes and against the
//! channel walls, and the cell-list pair search it runs on.

use ciliasim::solid::{CellList, ChannelWalls, MorseContact};
use glam::DVec3;

/// splitmix64, for reproducible random point sets without a dependency.
struct Rng(u64);
impl Rng {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn point(&mut self, lo: DVec3, hi: DVec3) -> DVec3 {
        lo + (hi - lo) * DVec3::new(self.unit(), self.unit(), self.unit())
    }
}

const BOX: [f64; 3] = [12.0, 10.0, 8.0];
const PERIODIC: [bool; 3] = [true, false, true];

#[test]
fn morse_contact_is_repulsive_only_and_vanishes_beyond_r0() {
    let m = MorseContact::default();
    assert_eq!((m.r0, m.epsilon, m.kappa), (1.8, 0.005, 1.0));
    for i in 1..1000 {
        let r = m.r0 * i as f64 / 1000.0;
        assert!(m.repulsion(r) > 0.0, "pushes apart at r = {r}");
        assert!(m.potential(r) > 0.0);
    }
    for r in [m.r0, m.r0 + 1e-9, 2.0, 5.0, 100.0] {
        assert_eq!(m.potential(r), 0.0);
        assert_eq!(m.repulsion(r), 0.0);
    }
    // Continuous at r0: both vanish there from below, the force linearly, the potential
    // quadratically, so a node crossing r0 feels no jump.
    let just_inside = m.r0 - 1e-6;
    assert!(m.repulsion(just_inside) < 2.0 * m.epsilon * 1e-6 * 1.01);
    assert!(m.potential(just_inside) < 1e-13);
}

/// Every node of `a` and `b` moved one at a time by +-h along each axis: the force the library
/// reports must be minus the central difference of the contact energy. With h = 1e-6 and an
/// energy of order eps = 5e-3 the difference quotient is accurate to ~1e-10 (truncation h^2
/// phi''' ~ 1e-14, rounding 1e-16 eps / h ~ 1e-12), so 1e-8 absolute is a safe bound.
#[test]
fn contact_forces_are_minus_the_gradient_of_the_contact_energy() {
    let m = MorseContact::default();
    let mut rng = Rng(11);
    let lo = DVec3::new(-1.0, 0.2, -1.0);
    let hi = DVec3::from_array(BOX) + DVec3::new(1.0, -0.2, 1.0);
    let mut a: Vec<DVec3> = (0..40).map(|_| rng.point(lo, hi)).collect();
    let mut b: Vec<DVec3> = (0..60).map(|_| rng.point(lo, hi)).collect();
    let walls = ChannelWalls {
        bottom: 0.0,
        top: BOX[1],
    };
    let mut cells = CellList::new(BOX, PERIODIC, m.r0).expect("cell list");
    let energy = |cells: &mut CellList,
                  a: &[DVec3],
                  b: &[DVec3],
                  fa: &mut Vec<DVec3>,
                  fb: &mut Vec<DVec3>| {
        fa.iter_mut()
            .chain(fb.iter_mut())
            .for_each(|f| *f = DVec3::ZERO);
        m.add_pair_forces(cells, a, b, fa, fb)
            .expect("buffers match")
            + m.add_wall_forces(&walls, a, fa)
    };
    let (mut fa, mut fb) = (vec![DVec3::ZERO; a.len()], vec![DVec3::ZERO; b.len()]);
    let e0 = energy(&mut cells, &a, &b, &mut fa, &mut fb);
    assert!(e0 > 0.0, "the random set has contacts");
    let (fa0, fb0) = (fa.clone(), fb.clone());
    let h = 1e-6;
    let (mut sa, mut sb) = (fa.clone(), fb.clone());
    for i in 0..a.len() {
        for axis in 0..3 {
            let x = a[i][axis];
            a[i][axis] = x + h;
            let up = energy(&mut cells, &a, &b, &mut sa, &mut sb);
            a[i][axis] = x - h;
            let down = energy(&mut cells, &a, &b, &mut sa, &mut sb);
            a[i][axis] = x;
            assert!(
                (fa0[i][axis] + (up - down) / (2.0 * h)).abs() < 1e-8,
                "a {i} axis {axis}"
            );
        }
    }
    for j in 0..b.len() {
        for axis in 0..3 {
            let x = b[j][axis];
            b[j][axis] = x + h;
            let up = energy(&mut cells, &a, &b, &mut sa, &mut sb);
            b[j][axis] = x - h;
            let down = energy(&mut cells, &a, &b, &mut sa, &mut sb);
            b[j][axis] = x;
            assert!(
                (fb0[j][axis] + (up - down) / (2.0 * h)).abs() < 1e-8,
                "b {j} axis {axis}"
            );
        }
    }
    // Pair forces are equal and opposite; the walls take the rest, only along y.
    let total: DVec3 = fa0.iter().chain(&fb0).sum();
    assert!(total.x.abs() < 1e-15 && total.z.abs() < 1e-15);
}

#[test]
fn wall_contact_pushes_nodes_back_into_the_channel() {
    let m = MorseContact::default();
    let walls = ChannelWalls {
        bottom: 0.0,
        top: 100.0,
    };
    let a = [
        DVec3::new(1.0, 0.5, 2.0),
        DVec3::new(1.0, 99.0, 2.0),
        DVec3::new(1.0, 50.0, 2.0),
    ];
    let mut f = vec![DVec3::ZERO; 3];
    m.add_wall_forces(&walls, &a, &mut f);
    assert!(f[0].y > 0.0 && f[1].y < 0.0 && f[2] == DVec3::ZERO);
    assert!(f.iter().all(|v| v.x == 0.0 && v.z == 0.0));
}

fn all_pairs(
    a: &[DVec3],
    b: &[DVec3],
    cutoff: f64,
    lengths: [f64; 3],
    periodic: [bool; 3],
) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    for (i, p) in a.iter().enumerate() {
        for (j, q) in b.iter().enumerate() {
            let mut d = *p - *q;
            for axis in 0..3 {
                if periodic[axis] {
                    d[axis] -= lengths[axis] * (d[axis] / lengths[axis]).round();
                }
            }
            if d.length() < cutoff {
                pairs.push((i, j));
            }
        }
    }
    pairs
}

#[test]
fn cell_list_finds_exactly_the_pairs_of_an_all_pairs_search() {
    let mut rng = Rng(5);
    // The channel box, a box only two cutoffs wide along z (fewer than three cells: each
    // neighbour cell must be visited once), and points outside the bounded axis and the
    // periodic range, which must be clamped and wrapped.
    for (lengths, cutoff) in [
        (BOX, 1.8),
        ([12.0, 10.0, 3.7], 1.8),
        ([60.0, 100.0, 60.0], 1.8),
    ] {
        let lo = DVec3::new(-5.0, -2.0, -5.0);
        let hi = DVec3::from_array(lengths) + DVec3::new(5.0, 2.0, 5.0);
        let count = if lengths[0] > 50.0 { 3000 } else { 400 };
        let a: Vec<DVec3> = (0..count).map(|_| rng.point(lo, hi)).collect();
        let b: Vec<DVec3> = (0..count).map(|_| rng.point(lo, hi)).collect();
        let mut cells = CellList::new(lengths, PERIODIC, cutoff).expect("cell list");
        let found = cells.pairs_within(&a, &b);
        let expected = all_pairs(&a, &b, cutoff, lengths, PERIODIC);
        println!("box {lengths:?}: {} pairs", found.len());
        assert!(!expected.is_empty());
        assert_eq!(found, expected);
    }
    assert!(
        CellList::new([3.0, 10.0, 10.0], PERIODIC, 1.8).is_err(),
        "cutoff above half the period"
    );
}

/// A cell list narrower than the contact range would miss pairs silently, so it is refused.
#[test]
fn contact_refuses_a_cell_list_narrower_than_its_range() {
    let m = MorseContact::default();
    let mut cells = CellList::new(BOX, PERIODIC, 1.0).expect("cell list");
    let a = [DVec3::ONE];
    let mut f = [DVec3::ZERO];
    assert!(
        m.add_pair_forces(&mut cells, &a, &a, &mut f.clone(), &mut f)
            .is_err()
    );
}

/// A particle pressed against the side of a cilium, away from the walls: the contact stage must
/// push the particle away (+x) and the cilium back (-x) with equal and opposite totals, since the
/// pair forces are central (rounding only, 1e-15 of the force).
#[test]
fn particle_touching_a_cilium_is_pushed_off_and_the_cilium_back() {
    use ciliasim::solid::{CiliumSpec, ParticleContact, ShellSpec, build_cilium, build_shell};
    let cilium = build_cilium(&CiliumSpec::default(), DVec3::new(30.0, 0.0, 30.0)).expect("cilium");
    // The cilium's +x face is at x = 32; the particle's outer surface reaches to 32 + 1.0.
    let particle = build_shell(&ShellSpec::default(), DVec3::new(43.0, 20.0, 30.0)).expect("shell");
    let mut contact = ParticleContact::new(
        MorseContact::default(),
        [60.0, 100.0, 60.0],
        [true, false, true],
    )
    .expect("contact");
    let mut fp = vec![DVec3::ZERO; particle.network.node_count()];
    let mut fc = vec![vec![DVec3::ZERO; cilium.network.node_count()]];
    let energy = contact
        .add_forces(&particle, std::slice::from_ref(&cilium), &mut fp, &mut fc)
        .expect("buffers match");
    let (on_particle, on_cilium): (DVec3, DVec3) = (fp.iter().sum(), fc[0].iter().sum());
    println!("contact energy {energy:.3e}, force on particle {on_particle}");
    assert!(energy > 0.0);
    assert!(on_particle.x > 0.0 && on_cilium.x < 0.0);
    assert!((on_particle + on_cilium).length() < 1e-15 * on_particle.length().max(1e-3));
    // Only outer nodes of the particle and surface nodes of the cilium take part.
    assert!(
        fp[particle.nodes_per_sphere..]
            .iter()
            .all(|f| *f == DVec3::ZERO)
    );
    let surface = cilium.surface.nodes();
    assert!(
        fc[0]
            .iter()
            .enumerate()
            .all(|(i, f)| *f == DVec3::ZERO || surface.contains(&(i as u32)))
    );
}

/// The reach box that lets the contact search skip far queries must never drop a true pair, also
/// for a compact set straddling a periodic boundary; and it must actually prune far points.
#[test]
fn reach_pruning_keeps_every_pair_of_a_compact_set_across_the_periodic_boundary() {
    let lengths = [60.0, 100.0, 60.0];
    let mut rng = Rng(9);
    // A blob around the x = 0 = 60 seam, stored partly unwrapped (x < 0).
    let b: Vec<DVec3> = (0..300)
        .map(|_| rng.point(DVec3::new(-6.0, 40.0, 20.0), DVec3::new(6.0, 52.0, 32.0)))
        .collect();
    let a: Vec<DVec3> = (0..5000)
        .map(|_| rng.point(DVec3::new(0.0, 0.0, 0.0), DVec3::from_array(lengths)))
        .collect();
    let cells = CellList::new(lengths, PERIODIC, 1.8).expect("cell list");
    let reach = cells.reach(&b).expect("non-empty");
    let pairs = all_pairs(&a, &b, 1.8, lengths, PERIODIC);
    assert!(pairs.len() > 10, "the test set has pairs");
    assert!(pairs.iter().all(|&(i, _)| cells.within_reach(a[i], reach)));
    let kept = a.iter().filter(|p| cells.within_reach(**p, reach)).count();
    println!(
        "{} pairs; reach keeps {kept} of {} queries",
        pairs.len(),
        a.len()
    );
    assert!(kept < a.len() / 10);
}
