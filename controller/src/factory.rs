//! Builds the loop's parts from the configuration, once, at start-up: the
//! only place (with [`crate::config`]) that knows both the configuration
//! and the algorithms.
//!
//! The estimator and the reference governor are chosen by their kind
//! (`estimator.kind`, `governor.kind`: typed enums, so an unknown name is
//! refused when the file is read, with the list of the known ones) and
//! returned boxed (`Box<dyn Estimator>`, `Box<dyn Governor>`): the loop
//! calls them through the trait, and the allocation happens here, before
//! the loop. Errors name the full key of the file.
//!
//! # Adding a variant
//!
//! 1. Write the type in your own module, implementing
//!    [`crate::estimator::Estimator`] or [`crate::governor::Governor`]
//!    (allocate in the constructor only), with its settings struct next to
//!    it (`#[serde(default, deny_unknown_fields, rename_all =
//!    "kebab-case")]`, a `validate()` returning [`Invalid`] with keys
//!    relative to the section).
//! 2. Add one field for the section in [`crate::config::GovernorConfig`]
//!    (table `[governor.<name>]`), call its `validate()` from
//!    [`ControllerConfig::validate`], and add a variant to
//!    [`GovernorKind`] (estimators: [`crate::estimator::EstimatorKind`]).
//! 3. Add its arm to [`build_governor`] (or [`crate::estimator::build`]).

use shared_msgs::plant::PlantDescription;

use crate::config::{ConfigError, ControllerConfig, GovernorKind};
use crate::demo_path::{DemoPath, Hold};
use crate::estimator::Estimator;
use crate::feedback::Pid;
use crate::governor::Governor;
use crate::mpc::contour::{self, ContourMpc, ContourMpcError};
use crate::mpc::fts::{FtsConfig, FtsGovernor};
use crate::validate::{Invalid, check};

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

/// The configured estimator, sized for the plant.
pub fn build_estimator(ctx: &BuildContext<'_>) -> Result<Box<dyn Estimator>, ConfigError> {
    let cfg = ctx.config.estimator.selected();
    crate::estimator::build(&cfg, ctx.plant).map_err(|e| match e {
        crate::estimator::EstimatorError::Setting(i) => i.under("estimator.subcount").into(),
        source => ConfigError::Estimator {
            kind: cfg.kind.name(),
            source,
        },
    })
}

/// The configured reference governor.
pub fn build_governor(ctx: &BuildContext<'_>) -> Result<Box<dyn Governor>, ConfigError> {
    let g = &ctx.config.governor;
    Ok(match g.kind {
        GovernorKind::DemoPath => Box::new(
            DemoPath::new(&g.demo_path, ctx.plant).map_err(|e| e.under("governor.demo-path"))?,
        ),
        GovernorKind::Hold => Box::<Hold>::default(),
        GovernorKind::FtsFeedback | GovernorKind::Ffmpc => {
            let cfg = fts_config(ctx.config, ctx.plant)?;
            let ffmpc = g.kind == GovernorKind::Ffmpc;
            Box::new(
                FtsGovernor::build(&cfg, ffmpc, !ctx.lockstep)
                    .map_err(|e| e.under("governor.fts"))?,
            )
        }
        GovernorKind::ContourMpc => Box::new(contour_mpc(ctx)?),
        GovernorKind::Identify => Box::new(
            crate::identify::Identify::new(&g.identify, ctx.plant, 1.0 / ctx.period_s)
                .map_err(|e| e.under("governor.identify"))?,
        ),
    })
}

/// `[governor.fts]` and the robust laws `[[feedback.axis]]` checked
/// against `plant` at the configured rate.
pub fn fts_config(
    config: &ControllerConfig,
    plant: &PlantDescription,
) -> Result<FtsConfig, ConfigError> {
    check_feedback_axes(config, plant)?;
    let dt = 1.0 / config.loop_.rate_hz;
    FtsConfig::new(&config.governor.fts, &config.feedback.axis, plant, dt)
        .map_err(|e| e.under("governor.fts").into())
}

/// The chapter 4 contour MPC predicting the loop the daemon runs: the plant
/// under this very PID.
pub fn contour_mpc(ctx: &BuildContext<'_>) -> Result<ContourMpc, ConfigError> {
    let (ac, bc, cc, dc) = build_feedback(ctx)?.state_space();
    contour::build(
        &ctx.config.governor.contour_mpc,
        ctx.plant,
        (&ac, &bc, &cc, &dc),
        ctx.period_s,
        !ctx.lockstep,
    )
    .map_err(contour_error)
}

/// A contour MPC settings error as a configuration error with its full key.
pub fn contour_error(e: ContourMpcError) -> ConfigError {
    match e {
        ContourMpcError::Invalid(i) => i.under("governor.contour-mpc").into(),
        ContourMpcError::Contour(c) => Invalid::new(
            "governor.contour-mpc.contour",
            c,
            "a preset name or a readable CSV of knots (contour-file)",
        )
        .into(),
    }
}

fn check_feedback_axes(
    config: &ControllerConfig,
    plant: &PlantDescription,
) -> Result<(), ConfigError> {
    let (_, m, p) = plant.dims();
    let axes = &config.feedback.axis;
    check(
        axes.len() == p && m == p,
        "feedback.axis",
        format!("{} tables", axes.len()),
        &format!(
            "one [[feedback.axis]] per output of plant {:?} ({p}; it has {m} inputs, and \
             the PID drives input i from output i)",
            plant.name
        ),
    )?;
    Ok(())
}

/// The feedback law: one PID per plant output, output `i` driving input `i`,
/// or per control axis through `feedback.decoupling`.
pub fn build_feedback(ctx: &BuildContext<'_>) -> Result<Pid, ConfigError> {
    check_feedback_axes(ctx.config, ctx.plant)?;
    let p = ctx.plant.dims().2;
    let decoupling = ctx.config.feedback.decoupling;
    if let Some(need) = decoupling.required_axes() {
        check(
            p == need,
            "feedback.decoupling",
            format!("{decoupling:?}"),
            &format!(
                "a plant with {need} outputs and {need} inputs (plant {:?} has {p}); or \"none\"",
                ctx.plant.name
            ),
        )?;
    }
    Ok(Pid::new(&ctx.config.feedback.axis, ctx.period_s).with_decoupling(decoupling))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::EstimatorKind;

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

    fn ctx<'a>(config: &'a ControllerConfig, plant: &'a PlantDescription) -> BuildContext<'a> {
        BuildContext {
            config,
            plant,
            period_s: 1e-3,
            lockstep: false,
        }
    }

    #[test]
    fn builds_every_kind_and_names_the_key_when_the_plant_does_not_fit() {
        let p = plant();
        let p = &p;
        let mut c = ControllerConfig::from_toml_str("[[feedback.axis]]\nkp = 1.0\n").unwrap();
        assert_eq!(build_estimator(&ctx(&c, p)).unwrap().name(), "quantized");
        assert_eq!(build_governor(&ctx(&c, p)).unwrap().name(), "demo-path");
        assert_eq!(build_feedback(&ctx(&c, p)).unwrap().n_axes(), 1);
        for kind in EstimatorKind::ALL {
            c.estimator.kind = kind;
            assert_eq!(build_estimator(&ctx(&c, p)).unwrap().name(), kind.name());
        }
        c.governor.kind = GovernorKind::Hold;
        assert_eq!(build_governor(&ctx(&c, p)).unwrap().name(), "hold");
        c.governor.kind = GovernorKind::Identify;
        assert_eq!(build_governor(&ctx(&c, p)).unwrap().name(), "identify");
        c.governor.identify.amplitude = vec![2.0];
        let e = build_governor(&ctx(&c, p)).err().unwrap().to_string();
        assert!(e.contains("governor.identify.amplitude[0]"), "{e}");
        c.governor.identify.amplitude.clear();
        // The FTS needs its stages; the contour MPC two outputs.
        c.governor.kind = GovernorKind::Ffmpc;
        let e = build_governor(&ctx(&c, p)).err().unwrap().to_string();
        assert!(
            e.contains("governor.fts.stage") && e.contains("0 tables"),
            "{e}"
        );
        c.governor.kind = GovernorKind::ContourMpc;
        let e = build_governor(&ctx(&c, p)).err().unwrap().to_string();
        assert!(e.contains("governor.contour-mpc"), "{e}");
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
