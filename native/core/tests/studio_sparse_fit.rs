//! Would a sparser fit leave a studio more to learn? (issue 35, docs/model.md "What a fit leaves
//! to learn"). `sdfm model probe` reports, per family, the share of the truth's non-additive part
//! R(b) = Δ(b) − Σₑ bₑΔ(eₑ) that the box-bounded least-squares fit of the weights leaves in the
//! residual (`truth_learnable_share`); the rest the fit explains with wrong weights, B·(b_fit − b),
//! and no model trained on fitted weights can learn it. This measures the same share, and the
//! fitted weights' RMS to the true ones, with an L1 pull λ·Σb added to the fit (λ in units of the
//! mean ‖Δₑ‖²), on 10 subjects of `sdfm synth --vertices 3000 --seed 4242`. Ignored by default
//! (about 15 s): `cargo test --release --locked -p sdfm --test studio_sparse_fit -- --ignored --nocapture`

use sdfm::synth::{SynthConfig, SynthDatabase};

fn fit_l1(g: &[f64], c: &[f64], e: usize, lambda: f64, lo: f64, hi: f64) -> Vec<f64> {
    // Coordinate descent on ½bᵀGb − cᵀb + λΣb over the box: exact per coordinate.
    let mut b = vec![0.0f64; e];
    for _ in 0..400 {
        let mut moved = 0.0f64;
        for k in 0..e {
            let rest: f64 = (0..e).filter(|&j| j != k).map(|j| g[k * e + j] * b[j]).sum();
            let new = ((c[k] - lambda - rest) / g[k * e + k]).clamp(lo, hi);
            moved = moved.max((new - b[k]).abs());
            b[k] = new;
        }
        if moved < 1e-7 {
            break;
        }
    }
    b
}

#[test]
#[ignore]
fn shares_left_to_learn_by_sparser_fits() {
    let config = SynthConfig { subjects: 10, vertices: 3000, seed: 4242, texture_size: 0, dynamic_subjects: 0, ..Default::default() };
    let db = SynthDatabase::new(&config).unwrap();
    let names = db.expression_names();
    let e = names.len();
    let families = sdfm::eval::nonlinearity::families(&names, 0);
    let mut rng = sdfm::synth::random::Rng::new(7);
    let combos: Vec<Vec<f32>> = sdfm::synth::performance::trajectory("combinations", 200, &mut rng);
    let (lo, hi) = (sdfm::synth::performance::FIT_BOUNDS.0 as f64, sdfm::synth::performance::FIT_BOUNDS.1 as f64);
    let alphas = [0.0, 0.003, 0.01, 0.03, 0.1];
    let mut sets: Vec<(String, Vec<Vec<f32>>)> = families.iter().filter(|f| !f.name.starts_with("extrapolation")).map(|f| (f.name.clone(), f.probes.clone())).collect();
    sets.push(("combination frames".into(), combos));
    for (label, probes) in &sets {
        // Per alpha: Σ‖R‖², Σ‖B(b_fit − b)‖², Σ(b_fit − b)², count of weights.
        let mut acc = vec![(0.0f64, 0.0f64, 0.0f64, 0usize); alphas.len()];
        for s in 0..config.subjects {
            let rig = db.rig(s).unwrap();
            let n = rig.positions(&vec![0.0; e]).unwrap();
            let deltas: Vec<Vec<f64>> = (0..e)
                .map(|k| {
                    let mut b = vec![0.0; e];
                    b[k] = 1.0;
                    rig.positions(&b).unwrap().iter().zip(&n).flat_map(|(p, q)| (0..3).map(move |i| (p[i] - q[i]) as f64)).collect()
                })
                .collect();
            let g: Vec<f64> = (0..e * e).map(|i| deltas[i / e].iter().zip(&deltas[i % e]).map(|(a, b)| a * b).sum()).collect();
            let mean_diag = (0..e).map(|k| g[k * e + k]).sum::<f64>() / e as f64;
            for b in probes {
                let x: Vec<f64> = rig.positions(b).unwrap().iter().zip(&n).flat_map(|(p, q)| (0..3).map(move |i| (p[i] - q[i]) as f64)).collect();
                let lin: Vec<f64> = (0..x.len()).map(|i| (0..e).map(|k| b[k] as f64 * deltas[k][i]).sum()).collect();
                let r2: f64 = x.iter().zip(&lin).map(|(a, l)| (a - l).powi(2)).sum();
                let c: Vec<f64> = (0..e).map(|k| deltas[k].iter().zip(&x).map(|(d, y)| d * y).sum()).collect();
                for (ai, &alpha) in alphas.iter().enumerate() {
                    let w = fit_l1(&g, &c, e, alpha * mean_diag, lo, hi);
                    let absorbed: f64 = (0..x.len()).map(|i| (0..e).map(|k| (w[k] - b[k] as f64) * deltas[k][i]).sum::<f64>().powi(2)).sum();
                    let werr: f64 = (0..e).map(|k| (w[k] - b[k] as f64).powi(2)).sum();
                    let a = &mut acc[ai];
                    a.0 += r2;
                    a.1 += absorbed;
                    a.2 += werr;
                    a.3 += e;
                }
            }
        }
        println!("{label}: {} probes × {} subjects", probes.len(), config.subjects);
        for (ai, alpha) in alphas.iter().enumerate() {
            let (r, ab, we, cnt) = acc[ai];
            println!("  L1 {alpha:>5} × mean ‖Δₑ‖²: learnable share of R (1 − absorbed/‖R‖²) {:.3}; weight RMS to the truth {:.4}", 1.0 - ab / r, (we / cnt as f64).sqrt());
        }
    }
}
