//! The figures of docs/synth.md's "The ICT head's rig": each mechanism's share of the
//! non-additive part on 10 identities × the probe's families (`eval::nonlinearity::families`,
//! seed 0), and the identity-specific share. Ignored by default (about a minute on 2 cores):
//! `cargo test --release --locked -p sdfm --test ict_rig_shares -- --ignored --nocapture`

use sdfm::synth::head_rig::{builtin_layout, mechanism_shares, HeadRig};

#[test]
#[ignore]
fn mechanism_shares_on_ten_identities() {
    let layout = builtin_layout().unwrap();
    let k = layout.head.identity_modes.len();
    // The coefficients `sdfm synth --head ict --seed 0` gives its first ten subjects.
    let c = sdfm::dataset::ict::gaussians(0, 10 * k);
    let rigs: Vec<HeadRig> = c.chunks(k).map(|c| HeadRig::new(layout.clone(), c)).collect();
    let families = sdfm::eval::nonlinearity::families(&layout.head.expressions, 0);
    let combinations: Vec<Vec<f32>> = families.iter().filter(|f| f.name == "pairs" || f.name == "three or more").flat_map(|f| f.probes.clone()).collect();
    // The pool the procedural database's share is measured on (eval::nonlinearity's tests).
    let pool: Vec<Vec<f32>> = families.iter().filter(|f| !f.name.starts_with("extrapolation")).flat_map(|f| f.probes.clone()).collect();
    let all: Vec<Vec<f32>> = families.iter().flat_map(|f| f.probes.clone()).collect();
    for (label, probes) in [("pairs and three or more", &combinations), ("intermediate intensities, pairs and three or more", &pool), ("every family", &all)] {
        let (shares, specific, total) = mechanism_shares(&rigs, probes).unwrap();
        let rms_mm = 10.0 * (total / (probes.len() * rigs.len() * rigs[0].vertex_count()) as f64).sqrt();
        println!("{label}: {} probes × {} identities, non-additive RMS {rms_mm:.3} mm per vertex, identity-specific {:.1} %", probes.len(), rigs.len(), 100.0 * specific);
        for (name, share) in shares {
            println!("  {name} off: the energy falls by {:.1} %", 100.0 * share);
        }
    }
}
