//! Builds the loop's parts from the configuration, once, at start-up.
//!
//! Estimators and reference governors are chosen by name (`estimator.kind`,
//! `governor.kind`) from the tables [`ESTIMATORS`] and [`GOVERNORS`] and
//! returned boxed (`Box<dyn Estimator>`, `Box<dyn Governor>`): the loop calls
//! them through the trait, and the allocation happens here, before the loop.
//!
//! # Adding a variant
//!
//! 1. Write the type in your own module, implementing
//!    [`crate::estimator::Estimator`] or [`crate::governor::Governor`]
//!    (allocate in the constructor only).
//! 2. If it has settings, add a serde section struct in your module
//!    (`#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]`)
//!    and one field for it in [`crate::config::EstimatorConfig`] or
//!    [`crate::config::GovernorConfig`] (table `[estimator.<name>]` /
//!    `[governor.<name>]`).
//! 3. Add one line to the table here: `("name", my_module::build)`, where
//!    `build: fn(&BuildContext) -> Result<Box<dyn ..>, ConfigError>` checks
//!    its settings against the plant and names the key on error.
//!
//! An unknown `kind` is refused with the list of the registered names.

use shared_msgs::plant::PlantDescription;

use crate::config::{ConfigError, ControllerConfig, invalid};
use crate::demo_path::{DemoPath, Hold};
use crate::estimator::{Estimator, Quantized};
use crate::feedback::Pid;
use crate::governor::Governor;

/// What a constructor may look at.
#[derive(Clone, Copy, Debug)]
pub struct BuildContext<'a> {
    /// The validated controller configuration.
    pub config: &'a ControllerConfig,
    /// The validated plant description.
    pub plant: &'a PlantDescription,
    /// Control period, s.
    pub period_s: f64,
    /// Lockstep (simulated time): parts must not depend on the wall clock
    /// (no time budgets), so that a run is reproducible.
    pub lockstep: bool,
}

/// Builds an estimator.
pub type EstimatorBuilder = fn(&BuildContext<'_>) -> Result<Box<dyn Estimator>, ConfigError>;

/// Builds a reference governor.
pub type GovernorBuilder = fn(&BuildContext<'_>) -> Result<Box<dyn Governor>, ConfigError>;

/// Registered estimators, by `estimator.kind`.
pub const ESTIMATORS: &[(&str, EstimatorBuilder)] = &[
    ("quantized", quantized),
    ("kalman", subcount::<{ SubKind::Kalman as u8 }>),
    ("curve_fit_r1", subcount::<{ SubKind::CurveFitR1 as u8 }>),
    ("curve_fit_r3", subcount::<{ SubKind::CurveFitR3 as u8 }>),
    ("event_based", subcount::<{ SubKind::EventBased as u8 }>),
    (
        "continuity_pos",
        subcount::<{ SubKind::ContinuityPos as u8 }>,
    ),
    (
        "continuity_pos_vel",
        subcount::<{ SubKind::ContinuityPosVel as u8 }>,
    ),
    (
        "continuity_pos_vel_r3",
        subcount::<{ SubKind::ContinuityPosVelR3 as u8 }>,
    ),
    (
        "continuity_pos_vel_acc",
        subcount::<{ SubKind::ContinuityPosVelAcc as u8 }>,
    ),
];

/// The chapter 2 estimators, by their index in
/// [`crate::estimator::EstimatorKind::ALL`].
#[derive(Clone, Copy)]
#[repr(u8)]
enum SubKind {
    Kalman = 1,
    CurveFitR1,
    CurveFitR3,
    EventBased,
    ContinuityPos,
    ContinuityPosVel,
    ContinuityPosVelR3,
    ContinuityPosVelAcc,
}

/// A chapter 2 estimator with the `[estimator.subcount]` settings, sized for
/// the plant (`crate::estimator::factory`).
fn subcount<const K: u8>(ctx: &BuildContext<'_>) -> Result<Box<dyn Estimator>, ConfigError> {
    let cfg = crate::estimator::EstimatorConfig {
        kind: crate::estimator::EstimatorKind::ALL[K as usize],
        ..ctx.config.estimator.subcount.clone()
    };
    crate::estimator::build(&cfg, ctx.plant).map_err(|e| {
        invalid(
            "estimator.subcount",
            format!("for estimator.kind {:?}", cfg.kind.name()),
            e.to_string(),
        )
    })
}

/// Registered reference governors, by `governor.kind`.
pub const GOVERNORS: &[(&str, GovernorBuilder)] = &[
    ("demo-path", demo_path),
    ("hold", hold),
    ("fts-feedback", crate::mpc::fts_governor::build_feedback),
    ("ffmpc", crate::mpc::fts_governor::build_ffmpc),
    ("contour-mpc", contour_mpc),
];

fn quantized(ctx: &BuildContext<'_>) -> Result<Box<dyn Estimator>, ConfigError> {
    let res: Vec<f64> = ctx.plant.outputs.iter().map(|o| o.resolution).collect();
    Ok(Box::new(Quantized::new(&res)))
}

fn demo_path(ctx: &BuildContext<'_>) -> Result<Box<dyn Governor>, ConfigError> {
    Ok(Box::new(DemoPath::new(
        &ctx.config.governor.demo_path,
        ctx.plant,
    )?))
}

fn contour_mpc(ctx: &BuildContext<'_>) -> Result<Box<dyn Governor>, ConfigError> {
    use crate::mpc::contour_governor::{ContourMpcError, build};
    // The MPC predicts the loop the daemon runs: this very PID.
    let (ac, bc, cc, dc) = build_feedback(ctx)?.state_space();
    let mut cfg = ctx.config.governor.contour_mpc.clone();
    if ctx.lockstep {
        // Deterministic runs: the iteration cap bounds the work instead.
        cfg.solver.deadline_us = 0;
    }
    let g = build(&cfg, ctx.plant, (&ac, &bc, &cc, &dc), ctx.period_s).map_err(|e| match e {
        ContourMpcError::Invalid {
            key,
            value,
            allowed,
        } => invalid(format!("governor.contour-mpc.{key}"), value, allowed),
        ContourMpcError::Contour(c) => invalid(
            "governor.contour-mpc.contour",
            c.to_string(),
            "a preset name or a readable CSV of knots (contour-file)",
        ),
    })?;
    Ok(g)
}

fn hold(_ctx: &BuildContext<'_>) -> Result<Box<dyn Governor>, ConfigError> {
    Ok(Box::<Hold>::default())
}

fn names<T>(table: &[(&str, T)]) -> String {
    let v: Vec<String> = table.iter().map(|(n, _)| format!("{n:?}")).collect();
    format!("one of {}", v.join(", "))
}

/// The configured estimator.
pub fn build_estimator(ctx: &BuildContext<'_>) -> Result<Box<dyn Estimator>, ConfigError> {
    let kind = &ctx.config.estimator.kind;
    match ESTIMATORS.iter().find(|(n, _)| n == kind) {
        Some((_, build)) => build(ctx),
        None => Err(invalid(
            "estimator.kind",
            format!("{kind:?}"),
            names(ESTIMATORS),
        )),
    }
}

/// The configured reference governor.
pub fn build_governor(ctx: &BuildContext<'_>) -> Result<Box<dyn Governor>, ConfigError> {
    let kind = &ctx.config.governor.kind;
    match GOVERNORS.iter().find(|(n, _)| n == kind) {
        Some((_, build)) => build(ctx),
        None => Err(invalid(
            "governor.kind",
            format!("{kind:?}"),
            names(GOVERNORS),
        )),
    }
}

/// The feedback law: one PID per plant output, output `i` driving input `i`,
/// or per control axis through `feedback.decoupling`.
pub fn build_feedback(ctx: &BuildContext<'_>) -> Result<Pid, ConfigError> {
    let (_, m, p) = ctx.plant.dims();
    let axes = &ctx.config.feedback.axis;
    if axes.len() != p || m != p {
        return Err(invalid(
            "feedback.axis",
            format!("{} tables", axes.len()),
            format!(
                "one [[feedback.axis]] per output of plant {:?} ({p}; it has {m} inputs, and \
                 the PID drives input i from output i)",
                ctx.plant.name
            ),
        ));
    }
    let decoupling = ctx.config.feedback.decoupling;
    if let Some(need) = decoupling.required_axes()
        && p != need
    {
        return Err(invalid(
            "feedback.decoupling",
            format!("{decoupling:?}"),
            format!(
                "a plant with {need} outputs and {need} inputs (plant {:?} has {p}); or \"none\"",
                ctx.plant.name
            ),
        ));
    }
    Ok(Pid::new(axes, ctx.period_s).with_decoupling(decoupling))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant() -> PlantDescription {
        PlantDescription::from_toml_str(
            r#"
            name = "mass"
            [model]
            a = [[0.0, 1.0], [0.0, -10.0]]
            b = [[0.0], [2.0]]
            c = [[1.0, 0.0]]
            [[input]]
            name = "u"
            limit = 1.0
            [[output]]
            name = "x"
            resolution = 1e-6
            "#,
        )
        .unwrap()
    }

    #[test]
    fn builds_registered_kinds_and_names_the_allowed_ones_otherwise() {
        let p = plant();
        let mut c = ControllerConfig::from_toml_str("[[feedback.axis]]\nkp = 1.0\n").unwrap();
        let p = &p;
        fn ctx<'a>(config: &'a ControllerConfig, plant: &'a PlantDescription) -> BuildContext<'a> {
            BuildContext {
                config,
                plant,
                period_s: 1e-3,
                lockstep: false,
            }
        }
        assert_eq!(build_estimator(&ctx(&c, p)).unwrap().name(), "quantized");
        assert_eq!(build_governor(&ctx(&c, p)).unwrap().name(), "demo-path");
        assert_eq!(build_feedback(&ctx(&c, p)).unwrap().n_axes(), 1);
        c.estimator.kind = "continuity_pos_vel".into();
        assert_eq!(
            build_estimator(&ctx(&c, p)).unwrap().name(),
            "continuity_pos_vel"
        );
        c.estimator.kind = "kalmann".into();
        c.governor.kind = "mpc".into();
        let e = build_estimator(&ctx(&c, p)).err().unwrap().to_string();
        assert!(
            e.contains("estimator.kind") && e.contains("kalmann") && e.contains("\"quantized\""),
            "{e}"
        );
        let e = build_governor(&ctx(&c, p)).err().unwrap().to_string();
        assert!(e.contains("governor.kind") && e.contains("\"hold\""), "{e}");
        c.feedback.axis.push(Default::default());
        let e = build_feedback(&ctx(&c, p)).unwrap_err().to_string();
        assert!(e.contains("feedback.axis") && e.contains("2 tables"), "{e}");
        c.feedback.axis.pop();
        c.feedback.decoupling = crate::feedback::Decoupling::TranslationRotation;
        let e = build_feedback(&ctx(&c, p)).unwrap_err().to_string();
        assert!(
            e.contains("feedback.decoupling") && e.contains("2 outputs"),
            "{e}"
        );
    }
}
