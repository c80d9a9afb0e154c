//! `tools experiment subcount --family N --seed S`: the speed sweep on `N`
//! generated stages ([`super::family`]) and the robustness table over every
//! stage x speed case: per estimator the worst and median ratio of its RMS
//! error to the quantized count's (position and velocity), the share of
//! cases where its position RMS is the lowest, and its divergences and
//! fallbacks. JSON: `family.estimators.<name>.{pos_ratio_worst,
//! pos_ratio_median, vel_ratio_worst, vel_ratio_median, best_share,
//! divergences, fallbacks}`.

use std::collections::BTreeMap;

use controller::estimator::{EstimatorConfig, EstimatorKind};
use serde::Serialize;

use super::family::{StageSummary, generate};
use super::metrics::flat;
use super::sim::{Feedback, run_estimators};
use super::{RAMP_S, SHORT_SPEEDS_UM_PER_MS, SPEEDS_UM_PER_MS, SWEEP, SubcountError, WARMUP_TICKS};
use crate::experiment::common::rms;

/// Triangle periods per run of the family (the quick form: a quarter).
pub const FAMILY_PERIODS: f64 = 2.0;

/// One estimator over the family.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Robustness {
    /// Worst (largest) position RMS / quantized position RMS.
    pub pos_ratio_worst: f64,
    /// Median of that ratio.
    pub pos_ratio_median: f64,
    /// Worst velocity RMS / quantized velocity RMS.
    pub vel_ratio_worst: f64,
    /// Median of that ratio.
    pub vel_ratio_median: f64,
    /// Share of the cases where its position RMS is the lowest of all.
    pub best_share: f64,
    /// Ticks flagged diverged, summed over the cases.
    pub divergences: u64,
    /// Ticks with a fallback (after a divergence or an edge more than a
    /// count from the prior), summed over the cases.
    pub fallbacks: u64,
}

/// Issue 16's targets on `continuity_pos_vel` over the cases.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FamilyTargets {
    /// Share of cases with position RMS <= 0.5 x quantized (target 0.95).
    pub pos_half_share: f64,
    /// Position RMS never above quantized.
    pub pos_never_above: bool,
    /// Velocity RMS never above quantized.
    pub vel_never_above: bool,
    /// Share of cases at >= 16 um/ms with position RMS below
    /// `curve_fit_r3`'s (target 0.9).
    pub beats_curve_fit_r3_fast_share: f64,
}

/// The family's report (`family` in the JSON).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Family {
    /// Seed of the family.
    pub seed: u64,
    /// Stages asked for.
    pub stages: usize,
    /// Speeds of the sweep, um/ms.
    pub speeds_um_per_ms: Vec<f64>,
    /// Stage x speed cases measured.
    pub cases: usize,
    /// Per estimator.
    pub estimators: BTreeMap<String, Robustness>,
    /// The targets of issue 16.
    pub targets: FamilyTargets,
    /// Every stage, in order.
    pub stage_list: Vec<StageSummary>,
    /// Stages whose generated PID did not hold the loop on the fine
    /// encoder (left out of every figure), with the reason.
    pub skipped: Vec<String>,
}

/// The JSON's top level.
#[derive(Debug, Clone, Serialize)]
pub struct FamilyReport {
    /// The family.
    pub family: Family,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Run the speed sweep on `stages` generated stages of `seed`.
pub fn run_family(
    seed: u64,
    stages: usize,
    quick: bool,
    pb: &indicatif::ProgressBar,
) -> Result<FamilyReport, SubcountError> {
    let speeds: &[f64] = if quick {
        &SHORT_SPEEDS_UM_PER_MS
    } else {
        &SPEEDS_UM_PER_MS
    };
    let periods = if quick { 0.5 } else { FAMILY_PERIODS };
    let ticks = (periods * 2.0 * RAMP_S * 1e3) as u64 + WARMUP_TICKS as u64;
    let names: Vec<&str> = SWEEP.iter().map(|k| k.name()).collect();
    let qi = SWEEP
        .iter()
        .position(|k| *k == EstimatorKind::Quantized)
        .expect("the sweep has the quantized count");
    let mut pos_ratio = vec![Vec::new(); SWEEP.len()];
    let mut vel_ratio = vec![Vec::new(); SWEEP.len()];
    let mut best = vec![0usize; SWEEP.len()];
    let mut div = vec![0u64; SWEEP.len()];
    let mut fb = vec![0u64; SWEEP.len()];
    let mut fam = Family {
        seed,
        stages,
        speeds_um_per_ms: speeds.to_vec(),
        ..Default::default()
    };
    // (speed, cpv pos ratio, cpv pos / cf3 pos)
    let mut cpv_cases = Vec::new();
    let cpv = names.iter().position(|n| *n == "continuity_pos_vel");
    let cf3 = names.iter().position(|n| *n == "curve_fit_r3");
    for index in 0..stages {
        let (setup, summary) = generate(seed, index)?;
        pb.set_message(summary.name.clone());
        let cfgs: Vec<EstimatorConfig> = SWEEP.iter().map(|k| setup.estimator(*k)).collect();
        let p = setup.model.outputs.len();
        let mut rows = Vec::new();
        let mut failed = None;
        for &speed in speeds {
            match run_estimators(&setup, &cfgs, Feedback::Fine, speed, ticks) {
                Ok((_, tr)) => rows.push((speed, tr)),
                Err(e @ SubcountError::Unstable { .. }) => {
                    failed = Some(format!("{}: {e}", summary.name));
                    break;
                }
                Err(e) => return Err(e),
            }
        }
        pb.inc(1);
        if let Some(f) = failed {
            fam.skipped.push(f);
            fam.stage_list.push(summary);
            continue;
        }
        for (speed, tr) in &rows {
            let mut pos = vec![0.0; SWEEP.len()];
            let mut vel = vec![0.0; SWEEP.len()];
            for j in 0..SWEEP.len() {
                let [y, yh, v, vh] = flat(tr, j, p);
                pos[j] = rms(y.iter().zip(&yh).map(|(a, b)| a - b));
                vel[j] = rms(v.iter().zip(&vh).map(|(a, b)| a - b));
                div[j] += tr.divergences[j];
                fb[j] += tr.fallbacks[j];
            }
            for j in 0..SWEEP.len() {
                pos_ratio[j].push(pos[j] / pos[qi]);
                vel_ratio[j].push(vel[j] / vel[qi]);
            }
            let b = (0..SWEEP.len())
                .min_by(|a, b| pos[*a].total_cmp(&pos[*b]))
                .expect("estimators");
            best[b] += 1;
            if let (Some(c), Some(f)) = (cpv, cf3) {
                cpv_cases.push((*speed, pos[c] / pos[qi], vel[c] / vel[qi], pos[c] / pos[f]));
            }
            fam.cases += 1;
        }
        fam.stage_list.push(summary);
    }
    for (j, name) in names.iter().enumerate() {
        let worst = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
        fam.estimators.insert(
            name.to_string(),
            Robustness {
                pos_ratio_worst: worst(&pos_ratio[j]),
                pos_ratio_median: median(&mut pos_ratio[j]),
                vel_ratio_worst: worst(&vel_ratio[j]),
                vel_ratio_median: median(&mut vel_ratio[j]),
                best_share: best[j] as f64 / fam.cases.max(1) as f64,
                divergences: div[j],
                fallbacks: fb[j],
            },
        );
    }
    let n = cpv_cases.len().max(1) as f64;
    let fast: Vec<_> = cpv_cases.iter().filter(|c| c.0 >= 16.0).collect();
    fam.targets = FamilyTargets {
        pos_half_share: cpv_cases.iter().filter(|c| c.1 <= 0.5).count() as f64 / n,
        pos_never_above: cpv_cases.iter().all(|c| c.1 <= 1.0),
        vel_never_above: cpv_cases.iter().all(|c| c.2 <= 1.0),
        beats_curve_fit_r3_fast_share: fast.iter().filter(|c| c.3 < 1.0).count() as f64
            / fast.len().max(1) as f64,
    };
    Ok(FamilyReport { family: fam })
}

/// The robustness table on stdout.
pub fn print_family(rep: &FamilyReport) {
    let f = &rep.family;
    println!(
        "subcount family: seed {}, {} stages ({} skipped: PID unstable), speeds {:?} um/ms, {} cases",
        f.seed,
        f.stages,
        f.skipped.len(),
        f.speeds_um_per_ms,
        f.cases
    );
    println!(
        "\n{:>22} {:>9} {:>9} {:>9} {:>9} {:>6} {:>6} {:>6}",
        "ratio to quantized",
        "pos worst",
        "pos med",
        "vel worst",
        "vel med",
        "best",
        "div",
        "fallb"
    );
    for (name, r) in &f.estimators {
        println!(
            "{name:>22} {:>9.3} {:>9.4} {:>9.3} {:>9.4} {:>5.0}% {:>6} {:>6}",
            r.pos_ratio_worst,
            r.pos_ratio_median,
            r.vel_ratio_worst,
            r.vel_ratio_median,
            100.0 * r.best_share,
            r.divergences,
            r.fallbacks
        );
    }
    let t = &f.targets;
    println!(
        "\ncontinuity_pos_vel: pos <= 0.5 x quantized in {:.1}% of cases (target 95%), never above quantized: pos {}, vel {}; beats curve_fit_r3 at >= 16 um/ms in {:.1}% (target 90%)",
        100.0 * t.pos_half_share,
        t.pos_never_above,
        t.vel_never_above,
        100.0 * t.beats_curve_fit_r3_fast_share
    );
    for s in &f.skipped {
        println!("skipped {s}");
    }
}
