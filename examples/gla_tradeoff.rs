//! The price of raising no load: envelope reduction against the allowed closed-/open-loop ratio
//! of the relative objective, on the 300 g case (the scaling case), one design per setting from
//! the structured start and the specification's random starts.
//!
//! `cargo run --release --example gla_tradeoff [SPEC.toml]` prints one row per setting: the
//! relative objective's ratio (none: the objective left out, objective 2's WRBM fraction 0.05 as
//! before it), the design objective, the main job's envelope reduction (H = 4..20 m, ten values),
//! the worst 1-cosine ratio over H = 4..50 m and the worst |G_CL|/|G_OL| over 0.3..5 rad/s.

use gustsweep::synth::gla::*;

fn main() {
    let spec0 = match std::env::args().nth(1) {
        Some(p) => GlaSpec::from_toml_str(&std::fs::read_to_string(p).unwrap()).unwrap(),
        None => GlaSpec::reference(),
    };
    let b = gustsweep::synth::reference_bundle().unwrap();
    let c = &b.cases[1];
    let plant = c.plant.continuous().unwrap();
    let margin = spec0.relative.as_ref().map_or(0.95, |r| r.ratio);
    let main_job: Vec<f64> = (0..10).map(|i| 4.0 + 16.0 * i as f64 / 9.0).collect();
    println!("| allowed ratio | relative.ratio | f | envelope reduction [%] | worst 1-cos ratio 4..50 m | worst band ratio 0.3..5 rad/s |");
    println!("|---|---|---|---|---|---|");
    for allowed in [Some(1.0), Some(1.05), Some(1.2), None] {
        let mut spec = spec0.clone();
        match allowed {
            Some(a) => {
                spec.relative
                    .as_mut()
                    .expect("[relative] in the spec")
                    .ratio = margin * a
            }
            None => {
                spec.relative = None;
                spec.objective2.fractions[0] = 0.05;
            }
        }
        let sc = scales(plant, &spec).unwrap();
        let m = design_model(&c.label, plant, &sc, &spec).unwrap();
        let mut chs = m.channels.clone();
        chs.push(rolloff_channel(&spec).unwrap());
        let start = static_law_start(
            gustsweep::synth::STATIC_AZ_GAIN,
            &sc,
            &spec,
            spec.optimiser.seed + 1,
        );
        let d = design(
            &c.label,
            &chs,
            &[start],
            &sc,
            &spec,
            spec.optimiser.random_starts,
            2,
        )
        .unwrap();
        let a = analyse(plant, &d.controller).unwrap();
        let g = gust_check(plant, &d.controller, b.airspeed_mps, &check_hgust_m()).unwrap();
        let e = gust_check(plant, &d.controller, b.airspeed_mps, &main_job).unwrap();
        let eo = e.iter().map(|x| x.ol_nm_per_mps).fold(0.0, f64::max);
        let ec = e.iter().map(|x| x.cl_nm_per_mps).fold(0.0, f64::max);
        let worst = g.iter().map(|x| x.ratio()).fold(0.0, f64::max);
        println!(
            "| {} | {} | {:.3} | {:.1} | {:.3} | {:.3} |",
            allowed.map_or("unconstrained".to_string(), |a| a.to_string()),
            spec.relative
                .as_ref()
                .map_or("-".to_string(), |r| format!("{:.4}", r.ratio)),
            d.f,
            100.0 * (1.0 - ec / eo),
            worst,
            a.wrbm_ratio_band
        );
    }
}
