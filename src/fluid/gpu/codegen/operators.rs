//! The collision operators' WGSL bodies (BGK and TRT, Ladd, MRT) and the thermal noise, written
//! out direction by direction from `crate::lattice`; `super` puts them into the stream-collide
//! kernel.

use super::{OperatorKind, dot_c, f32_lit, signed_sum};
use crate::fluid::fluctuations;
use crate::lattice::{C, MOMENTS, MRT_BASIS, MRT_NORMS, MRT_ODD, OPPOSITE, Q, W};
use std::fmt::Write;

/// drho and j of `g0..g18` (twin of `collide::moments`).
pub(super) fn moments() -> String {
    let mut s = String::new();
    writeln!(s, "    let drho = {};", signed_sum(|_| 1, "g")).expect("write");
    for (a, name) in ["jx", "jy", "jz"].iter().enumerate() {
        writeln!(s, "    let {name} = {};", signed_sum(|i| C[i][a], "g")).expect("write");
    }
    s
}

/// Guo-forced velocity and the products both operators use.
fn velocity_block() -> String {
    "    let rho = rho0 + drho;\n\
     \x20   let ux = (jx + 0.5 * fx) / rho;\n\
     \x20   let uy = (jy + 0.5 * fy) / rho;\n\
     \x20   let uz = (jz + 0.5 * fz) / rho;\n"
        .into()
}

/// BGK / TRT with the Guo force (twin of `collide::collide_two_rate`), pair by pair
/// (`(i, OPPOSITE[i])`).
pub(super) fn collide_two_rate() -> String {
    let mut s = moments();
    s.push_str(&velocity_block());
    s.push_str(
        "    let uu = ux * ux + uy * uy + uz * uz;\n\
         \x20   let uf = ux * fx + uy * fy + uz * fz;\n\
         \x20   let wp = params.omega_plus;\n\
         \x20   let wm = params.omega_minus;\n\
         \x20   let fp = 1.0 - 0.5 * wp;\n\
         \x20   let fm = 1.0 - 0.5 * wm;\n",
    );
    let w0 = f32_lit(W[0]);
    writeln!(
        s,
        "    let h0 = g0 - wp * (g0 - {w0} * (drho + rho * (-1.5 * uu))) + fp * {w0} * (-3.0 * uf);"
    )
    .expect("write");
    let mut i = 1;
    while i < Q {
        let o = OPPOSITE[i];
        assert_eq!(
            o,
            i + 1,
            "the generator pairs each direction with the next one"
        );
        let w = f32_lit(W[i]);
        writeln!(
            s,
            "    {{\n\
             \x20       let cu = {cu};\n\
             \x20       let cf = {cf};\n\
             \x20       let gp = 0.5 * (g{i} + g{o});\n\
             \x20       let gm = 0.5 * (g{i} - g{o});\n\
             \x20       let ep = {w} * (drho + rho * (4.5 * cu * cu - 1.5 * uu));\n\
             \x20       let em = {w} * rho * 3.0 * cu;\n\
             \x20       let even = -wp * (gp - ep) + fp * {w} * (-3.0 * uf + 9.0 * cu * cf);\n\
             \x20       let odd = -wm * (gm - em) + fm * {w} * 3.0 * cf;\n\
             \x20       h{i} = g{i} + even + odd;\n\
             \x20       h{o} = g{o} + even - odd;\n\
             \x20   }}",
            cu = dot_c(i, ["ux", "uy", "uz"]),
            cf = dot_c(i, ["fx", "fy", "fz"]),
        )
        .expect("write");
        i += 2;
    }
    declare_outputs(s)
}

/// The hash and the unit draw of the thermal noise (twins of `fluctuations::hash32` and
/// `fluctuations::unit_draw`).
pub(super) fn noise_functions() -> String {
    format!(
        "fn hash32(v: u32) -> u32 {{\n\
         \x20   var x = v;\n\
         \x20   x = x ^ (x >> 16u);\n\
         \x20   x = x * 0x7feb352du;\n\
         \x20   x = x ^ (x >> 15u);\n\
         \x20   x = x * 0x846ca68bu;\n\
         \x20   x = x ^ (x >> 16u);\n\
         \x20   return x;\n\
         }}\n\n\
         // (2k + 1) / 2^24 - 1/2 with k the top 23 bits (exact in f32), times sqrt(12).\n\
         fn unit_draw(r: u32) -> f32 {{\n\
         \x20   return ((f32(r >> 9u) * 2.0 + 1.0) / 16777216.0 - 0.5) * {scale};\n\
         }}\n",
        scale = f32_lit(fluctuations::UNIFORM_SCALE)
    )
}

/// `t0..t18`: the collided `h0..h18` with the thermal noise of the cell added (twin of
/// `fluctuations::add_noise`), with the cell's pre-collision density deviation `drho`.
pub(super) fn thermal_noise(op: OperatorKind) -> String {
    let sw = |i: usize| f32_lit(W[i].sqrt());
    let mut s = String::from("    // Thermal noise (fluctuations.rs).\n");
    writeln!(
        s,
        "    let noise_base = hash32(params.noise_key ^ hash32(cell));"
    )
    .expect("write");
    for i in 0..Q {
        writeln!(
            s,
            "    let z{i} = unit_draw(hash32(noise_base + {}u));",
            (i as u32 + 1).wrapping_mul(fluctuations::DIRECTION_STRIDE)
        )
        .expect("write");
    }
    let weighted_sum = |coef: &dyn Fn(usize) -> f64| {
        let terms: Vec<String> = (0..Q)
            .filter(|&i| coef(i) != 0.0)
            .map(|i| format!("{} * z{i}", f32_lit(W[i].sqrt() * coef(i))))
            .collect();
        terms.join(" + ")
    };
    writeln!(s, "    let s0 = {};", weighted_sum(&|_| 1.0)).expect("write");
    for (a, name) in ["s1x", "s1y", "s1z"].iter().enumerate() {
        writeln!(s, "    let {name} = {};", weighted_sum(&|i| C[i][a] as f64)).expect("write");
    }
    writeln!(
        s,
        "    let amp = sqrt(3.0 * (rho0 + drho) * params.noise_kt);"
    )
    .expect("write");
    // 3 sqrt(w_i) c_i . s1, the momentum part of direction i.
    let momentum = |i: usize| -> String {
        let d = dot_c(i, ["s1x", "s1y", "s1z"]);
        format!("3.0 * {} * {d}", sw(i))
    };
    match op {
        OperatorKind::TwoRate => {
            s.push_str(
                "    let a_even = sqrt(max(params.omega_plus * (2.0 - params.omega_plus), 0.0));\n\
                 \x20   let a_odd = sqrt(max(params.omega_minus * (2.0 - params.omega_minus), 0.0));\n",
            );
            writeln!(
                s,
                "    let t0 = h0 + amp * {w} * (a_even * (z0 - {w} * s0));",
                w = sw(0)
            )
            .expect("write");
            let mut i = 1;
            while i < Q {
                let o = OPPOSITE[i];
                writeln!(
                    s,
                    "    let pe{i} = 0.5 * (z{i} + z{o}) - {w} * s0;\n\
                     \x20   let po{i} = 0.5 * (z{i} - z{o}) - {m};\n\
                     \x20   let t{i} = h{i} + amp * {w} * (a_even * pe{i} + a_odd * po{i});\n\
                     \x20   let t{o} = h{o} + amp * {w} * (a_even * pe{i} - a_odd * po{i});",
                    w = sw(i),
                    m = momentum(i),
                )
                .expect("write");
                i += 2;
            }
        }
        OperatorKind::Ladd => {
            s.push_str(
                "    let a_shear = sqrt(max(-params.lambda_shear * (2.0 + params.lambda_shear), 0.0));\n\
                 \x20   let a_bulk = sqrt(max(-params.lambda_bulk * (2.0 + params.lambda_bulk), 0.0));\n",
            );
            let pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2)];
            let hab = |i: usize, (a, b): (usize, usize)| {
                (C[i][a] * C[i][b]) as f64 - if a == b { 1.0 / 3.0 } else { 0.0 }
            };
            for (k, p) in pairs.iter().enumerate() {
                writeln!(s, "    let s2_{k} = {};", weighted_sum(&|i| hab(i, *p))).expect("write");
            }
            s.push_str("    let s2_trace = s2_0 + s2_1 + s2_2;\n");
            for i in 0..Q {
                let terms: Vec<String> = pairs
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| hab(i, **p) != 0.0)
                    .map(|(k, p)| {
                        let m = if p.0 == p.1 { 1.0 } else { 2.0 };
                        format!("{} * s2_{k}", f32_lit(m * hab(i, *p)))
                    })
                    .collect();
                let c2 = (C[i][0] * C[i][0] + C[i][1] * C[i][1] + C[i][2] * C[i][2]) as f64;
                writeln!(
                    s,
                    "    let stress{i} = {w} * 4.5 * ({h});\n\
                     \x20   let trace{i} = {w} * {t} * s2_trace * 1.5;\n\
                     \x20   let ghost{i} = z{i} - {w} * (s0 + {m}) - stress{i};\n\
                     \x20   let t{i} = h{i} + amp * {w} * (ghost{i} + a_shear * (stress{i} - trace{i}) + a_bulk * trace{i});",
                    w = sw(i),
                    h = terms.join(" + "),
                    t = f32_lit(c2 - 1.0),
                    m = if i == 0 {
                        "0.0".to_string()
                    } else {
                        format!("3.0 * {}", dot_c(i, ["s1x", "s1y", "s1z"]))
                    },
                )
                .expect("write");
            }
        }
        OperatorKind::Mrt => {
            panic!("thermal noise is not defined for MRT (fluctuations.rs refuses it)")
        }
    }
    s
}

/// `var h1..h18` declared before the pair blocks that assign them.
fn declare_outputs(body: String) -> String {
    let mut s = String::new();
    for i in 1..Q {
        writeln!(s, "    var h{i}: f32;").expect("write");
    }
    s + &body
}

/// The Ladd operator (twin of `collide::collide_ladd`): rebuild from drho, j + F and the relaxed
/// second moment; the kinetic modes come out zero.
pub(super) fn collide_ladd() -> String {
    let mut s = moments();
    // Second moment of the deviations, order xx, yy, zz, xy, xz, yz.
    let pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];
    let names = ["xx", "yy", "zz", "xy", "xz", "yz"];
    for (k, &(a, b)) in pairs.iter().enumerate() {
        let coef = |i: usize| if i == 0 { 0 } else { C[i][a] * C[i][b] };
        writeln!(s, "    let p{} = {};", names[k], signed_sum(coef, "g")).expect("write");
    }
    s.push_str(&velocity_block());
    s.push_str(
        "    let third = 1.0 / 3.0;\n\
         \x20   let ls = params.lambda_shear;\n\
         \x20   let lb = params.lambda_bulk;\n\
         \x20   let uxx = ux * ux;\n    let uyy = uy * uy;\n    let uzz = uz * uz;\n\
         \x20   let uxy = ux * uy;\n    let uxz = ux * uz;\n    let uyz = uy * uz;\n\
         \x20   let fxx = 2.0 * ux * fx;\n    let fyy = 2.0 * uy * fy;\n    let fzz = 2.0 * uz * fz;\n\
         \x20   let fxy = ux * fy + uy * fx;\n    let fxz = ux * fz + uz * fx;\n    let fyz = uy * fz + uz * fy;\n\
         \x20   let nxx = pxx - drho * third - rho * uxx;\n\
         \x20   let nyy = pyy - drho * third - rho * uyy;\n\
         \x20   let nzz = pzz - drho * third - rho * uzz;\n\
         \x20   let nxy = pxy - rho * uxy;\n    let nxz = pxz - rho * uxz;\n    let nyz = pyz - rho * uyz;\n\
         \x20   let tr = nxx + nyy + nzz;\n\
         \x20   let tr_f = fxx + fyy + fzz;\n\
         \x20   let shear = 1.0 + ls;\n    let bulk = 1.0 + lb;\n\
         \x20   let shear_f = 1.0 + 0.5 * ls;\n    let bulk_f = 1.0 + 0.5 * lb;\n\
         \x20   let iso = tr * third;\n    let iso_f = tr_f * third;\n\
         \x20   let qxx = rho * uxx + shear * (nxx - iso) + bulk * iso + shear_f * (fxx - iso_f) + bulk_f * iso_f;\n\
         \x20   let qyy = rho * uyy + shear * (nyy - iso) + bulk * iso + shear_f * (fyy - iso_f) + bulk_f * iso_f;\n\
         \x20   let qzz = rho * uzz + shear * (nzz - iso) + bulk * iso + shear_f * (fzz - iso_f) + bulk_f * iso_f;\n\
         \x20   let qxy = rho * uxy + shear * nxy + shear_f * fxy;\n\
         \x20   let qxz = rho * uxz + shear * nxz + shear_f * fxz;\n\
         \x20   let qyz = rho * uyz + shear * nyz + shear_f * fyz;\n\
         \x20   let q_tr = qxx + qyy + qzz;\n\
         \x20   let jsx = jx + fx;\n    let jsy = jy + fy;\n    let jsz = jz + fz;\n",
    );
    // The rebuild a pair of opposite directions at a time, as `collide::collide_ladd` does it.
    writeln!(
        s,
        "    let e0 = drho - 1.5 * q_tr;\n    let h0 = {} * e0;",
        f32_lit(W[0])
    )
    .expect("write");
    for (i, c) in C.iter().enumerate().skip(1).step_by(2) {
        let mut pcc: Vec<String> = Vec::new();
        for (a, n) in ["qxx", "qyy", "qzz"].iter().enumerate() {
            if c[a] != 0 {
                pcc.push((*n).to_string());
            }
        }
        for (k, &(a, b)) in pairs.iter().enumerate().skip(3) {
            match c[a] * c[b] {
                0 => {}
                1 => pcc.push(format!("2.0 * q{}", names[k])),
                _ => pcc.push(format!("-2.0 * q{}", names[k])),
            }
        }
        let w = f32_lit(W[i]);
        let cj = dot_c(i, ["jsx", "jsy", "jsz"]);
        let o = OPPOSITE[i];
        writeln!(
            s,
            "    let e{i} = e0 + 4.5 * ({});\n\
             \x20   let d{i} = 3.0 * {cj};\n\
             \x20   let h{i} = {w} * (e{i} + d{i});\n\
             \x20   let h{o} = {w} * (e{i} - d{i});",
            pcc.join(" + ")
        )
        .expect("write");
    }
    s
}

/// `sum_n c_n x_n` over integer coefficients, zero terms left out, as a WGSL expression.
fn integer_combination(terms: impl IntoIterator<Item = (i32, String)>) -> String {
    let mut s = String::new();
    for (c, x) in terms.into_iter().filter(|(c, _)| *c != 0) {
        let term = match c.abs() {
            1 => x,
            m => format!("{m}.0 * {x}"),
        };
        let sign = if c < 0 { "-" } else { "+" };
        if s.is_empty() {
            s = if c < 0 { format!("-{term}") } else { term };
        } else {
            write!(s, " {sign} {term}").expect("write");
        }
    }
    if s.is_empty() { "0.0".into() } else { s }
}

/// The uniform field holding the rate of MRT moment k (`MrtRates::per_moment`), or `None` for a
/// conserved moment.
fn mrt_rate(k: usize) -> Option<&'static str> {
    match k {
        0 | 3 | 5 | 7 => None,
        1 => Some("params.mrt_s_e"),
        2 => Some("params.mrt_s_epsilon"),
        4 | 6 | 8 => Some("params.mrt_s_q"),
        9 | 11 | 13 | 14 | 15 => Some("params.mrt_s_nu"),
        10 | 12 => Some("params.mrt_s_pi"),
        16..=18 => Some("params.mrt_s_m"),
        _ => unreachable!("the D3Q19 basis has 19 moments"),
    }
}

/// The moments of w_i [d + 3 c.v + 4.5 c c : P - 1.5 tr P] (twin of
/// `collide::mrt_equilibrium_moments`), as WGSL lines `let {name}{k} = ...;` for the relaxed
/// moments; `p` names P's components by the suffixes xx, yy, zz, xy, xz, yz.
fn mrt_equilibrium_moments(name: &str, d: &str, v: [&str; 3], p: &str) -> String {
    let mut s = String::new();
    writeln!(s, "    let {name}_tr = {p}xx + {p}yy + {p}zz;").expect("write");
    writeln!(s, "    let {name}_pxx = 3.0 * {p}xx - {name}_tr;").expect("write");
    writeln!(s, "    let {name}_pww = {p}yy - {p}zz;").expect("write");
    let lines = [
        (1, format!("-11.0 * {d} + 19.0 * {name}_tr")),
        (2, format!("3.0 * {d} - 5.5 * {name}_tr")),
        (4, format!("-(2.0 / 3.0) * {}", v[0])),
        (6, format!("-(2.0 / 3.0) * {}", v[1])),
        (8, format!("-(2.0 / 3.0) * {}", v[2])),
        (9, format!("{name}_pxx")),
        (10, format!("-0.5 * {name}_pxx")),
        (11, format!("{name}_pww")),
        (12, format!("-0.5 * {name}_pww")),
        (13, format!("{p}xy")),
        (14, format!("{p}yz")),
        (15, format!("{p}xz")),
    ];
    for (k, e) in lines {
        writeln!(s, "    let {name}{k} = {e};").expect("write");
    }
    s
}

/// MRT with the d'Humieres et al. (2002) basis and the Guo force in moment space (twin of
/// `collide::collide_mrt`): moments from pair sums and differences, relaxation toward the
/// projected equilibrium, back through M^T D^-1. The third-order moments m have zero equilibrium
/// and source, so they only decay.
pub(super) fn collide_mrt() -> String {
    let mut s = moments();
    s.push_str(&velocity_block());
    s.push_str(
        "    let vx = jx + 0.5 * fx;
    let vy = jy + 0.5 * fy;
    let vz = jz + 0.5 * fz;
             let exx = vx * ux;
    let eyy = vy * uy;
    let ezz = vz * uz;
             let exy = vx * uy;
    let exz = vx * uz;
    let eyz = vy * uz;
             let sxx = 2.0 * ux * fx;
    let syy = 2.0 * uy * fy;
    let szz = 2.0 * uz * fz;
             let sxy = ux * fy + uy * fx;
    let sxz = ux * fz + uz * fx;
    let syz = uy * fz + uz * fy;
",
    );
    s.push_str(&mrt_equilibrium_moments(
        "meq",
        "drho",
        ["vx", "vy", "vz"],
        "e",
    ));
    s.push_str(&mrt_equilibrium_moments(
        "msrc",
        "0.0",
        ["fx", "fy", "fz"],
        "s",
    ));
    let mut i = 1;
    while i < Q {
        let o = OPPOSITE[i];
        writeln!(
            s,
            "    let sum{i} = g{i} + g{o};
    let dif{i} = g{i} - g{o};"
        )
        .expect("write");
        i += 2;
    }
    let pairs: Vec<usize> = (1..Q).step_by(2).collect();
    for k in 0..MOMENTS {
        let inv = f32_lit(1.0 / MRT_NORMS[k] as f64);
        let Some(rate) = mrt_rate(k) else {
            if k != 0 {
                let f = ["fx", "fy", "fz"][(k - 3) / 2];
                writeln!(s, "    let a{k} = {f} * {inv};").expect("write");
            }
            continue;
        };
        let m = if MRT_ODD[k] {
            integer_combination(pairs.iter().map(|&i| (MRT_BASIS[k][i], format!("dif{i}"))))
        } else {
            integer_combination(
                std::iter::once((MRT_BASIS[k][0], "g0".to_string()))
                    .chain(pairs.iter().map(|&i| (MRT_BASIS[k][i], format!("sum{i}")))),
            )
        };
        writeln!(s, "    let m{k} = {m};").expect("write");
        if k >= 16 {
            writeln!(s, "    let a{k} = -{rate} * m{k} * {inv};").expect("write");
        } else {
            writeln!(
                s,
                "    let a{k} = (-{rate} * (m{k} - meq{k}) + (1.0 - 0.5 * {rate}) * msrc{k}) * {inv};"
            )
            .expect("write");
        }
    }
    let back = |i: usize, odd: bool| {
        integer_combination(
            (1..MOMENTS)
                .filter(|&k| MRT_ODD[k] == odd)
                .map(|k| (MRT_BASIS[k][i], format!("a{k}"))),
        )
    };
    writeln!(s, "    let h0 = g0 + {};", back(0, false)).expect("write");
    let mut i = 1;
    while i < Q {
        let o = OPPOSITE[i];
        writeln!(
            s,
            "    let even{i} = {};
    let odd{i} = {};
                 let h{i} = g{i} + even{i} + odd{i};
    let h{o} = g{o} + even{i} - odd{i};",
            back(i, false),
            back(i, true)
        )
        .expect("write");
        i += 2;
    }
    s
}
