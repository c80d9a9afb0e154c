//! The plant description both processes read from one TOML file.
//!
//! ```toml
//! name = "maps"
//! length-unit = "m"          # unit of every output (and of `resolution`)
//! input-unit = "V"
//!
//! [model]                    # continuous time, seconds: x' = A x + B u, y = C x + D u
//! a = [[0.0, 1.0], [0.0, -50.0]]
//! b = [[0.0], [1.0e-4]]
//! c = [[1.0, 0.0]]
//! # d = [[0.0]]              # optional, zero by default
//!
//! [[input]]                  # one table per column of B, in order
//! name = "x"
//! limit = 0.2                # |u| <= limit
//!
//! [[output]]                 # one table per row of C, in order: one encoder each
//! name = "x"
//! resolution = 5.0e-9        # length of one count
//! # max-velocity = 0.05      # optional: fastest move, length unit per s (frames moving faster are refused)
//!
//! [sim]                      # only the sim-plant reads this table
//! frame-rate-hz = 10000.0
//! position-noise = 0.0       # std dev of the encoder's position noise, length units
//! input-disturbance = 0.0    # std dev of a force-like disturbance added to each input, input units
//! input-disturbance-correlation-s = 0.02
//! ```
//!
//! Loading ([`PlantDescription::from_toml_str`], feature `std`) validates
//! once and names the key, the value and what is allowed on any error.

use alloc::string::{String, ToString};
use alloc::vec::Vec;
use nalgebra::DMatrix;

use crate::msgs::{MAX_AXES, MAX_STATES};

/// Continuous-time linear time-invariant model, time in seconds.
#[derive(Clone, Debug, PartialEq)]
pub struct StateSpace {
    /// n x n.
    pub a: DMatrix<f64>,
    /// n x m.
    pub b: DMatrix<f64>,
    /// p x n.
    pub c: DMatrix<f64>,
    /// p x m.
    pub d: DMatrix<f64>,
}

/// Exact zero-order-hold discretisation of a [`StateSpace`] for one period.
#[derive(Clone, Debug, PartialEq)]
pub struct Discrete {
    /// `e^(A dt)`.
    pub ad: DMatrix<f64>,
    /// `int_0^dt e^(A s) ds B`.
    pub bd: DMatrix<f64>,
    /// Unchanged `C`.
    pub c: DMatrix<f64>,
    /// Unchanged `D`.
    pub d: DMatrix<f64>,
    /// The period, seconds.
    pub dt: f64,
}

impl StateSpace {
    /// States.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }
    /// Inputs.
    pub fn m(&self) -> usize {
        self.b.ncols()
    }
    /// Outputs.
    pub fn p(&self) -> usize {
        self.c.nrows()
    }

    /// Exact zero-order hold over `dt` seconds: one matrix exponential of the
    /// augmented matrix `[[A, B], [0, 0]] dt`, whose top blocks are
    /// `(e^(A dt), int_0^dt e^(A s) ds B)`. Needs `std` (nalgebra's `exp`).
    #[cfg(feature = "std")]
    pub fn zoh(&self, dt: f64) -> Discrete {
        let (n, m) = (self.n(), self.m());
        let mut aug = DMatrix::<f64>::zeros(n + m, n + m);
        aug.view_mut((0, 0), (n, n)).copy_from(&(&self.a * dt));
        aug.view_mut((0, n), (n, m)).copy_from(&(&self.b * dt));
        let e = aug.exp();
        Discrete {
            ad: e.view((0, 0), (n, n)).into_owned(),
            bd: e.view((0, n), (n, m)).into_owned(),
            c: self.c.clone(),
            d: self.d.clone(),
            dt,
        }
    }
}

/// Highest `sim.frame-rate-hz`: a 10 us frame period.
pub const MAX_FRAME_RATE_HZ: f64 = 1.0e5;

/// One actuator channel (a column of `B`).
#[derive(Clone, Debug, PartialEq)]
pub struct InputSpec {
    /// Name shown in reports.
    pub name: String,
    /// Drive limit: the command satisfies `|u| <= limit`, in the input unit.
    pub limit: f64,
}

/// One measured output (a row of `C`) with its encoder.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputSpec {
    /// Name shown in reports.
    pub name: String,
    /// Length of one encoder count, in the length unit.
    pub resolution: f64,
    /// Fastest the stage can move this output, length unit per second
    /// (`max-velocity`, optional): the controller refuses a frame whose count
    /// moved further than this allows since the last one (reason `motion`),
    /// on top of the edge-count bound every frame must meet. Absent: only
    /// the edges bound the move.
    pub max_velocity: Option<f64>,
}

/// Settings only the sim-plant uses; a hardware bridge ignores them.
#[derive(Clone, Debug, PartialEq)]
pub struct SimSettings {
    /// Sensor frames per second in real-time mode.
    pub frame_rate_hz: f64,
    /// Standard deviation of white position noise added to each output
    /// before quantisation (length unit). Makes edges chatter near a level.
    pub position_noise: f64,
    /// Correlation time of the position noise, seconds (the noise is
    /// band-limited so chatter has a realistic rate).
    pub noise_correlation_s: f64,
    /// Standard deviation of the edge timestamp jitter, ns.
    pub timestamp_jitter_ns: f64,
    /// Standard deviation of a band-limited disturbance added to every input
    /// after the amplifier clamp (input unit): the force ripple, cogging,
    /// friction and cable forces a real stage feels, which no identified
    /// model predicts. Independent per input; 0 (the default) turns it off.
    pub input_disturbance: f64,
    /// Correlation time of the input disturbance, seconds (a first-order
    /// Gauss-Markov process held piecewise constant on a grid of an eighth
    /// of it, so the zero-order-hold propagation stays exact).
    pub input_disturbance_correlation_s: f64,
    /// Seed of every random source of the plant.
    pub seed: u64,
    /// Real-time mode: no valid command for this long drives the output to
    /// zero and sets the watchdog flag, ms.
    pub watchdog_ms: f64,
    /// Initial state (zeros when absent).
    pub initial_state: Vec<f64>,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            frame_rate_hz: 10_000.0,
            position_noise: 0.0,
            noise_correlation_s: 1.0e-4,
            timestamp_jitter_ns: 0.0,
            input_disturbance: 0.0,
            input_disturbance_correlation_s: 0.02,
            seed: 1,
            watchdog_ms: 50.0,
            initial_state: Vec::new(),
        }
    }
}

/// A validated plant description.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantDescription {
    /// Preset or user name.
    pub name: String,
    /// Unit of the outputs and of the encoder resolution.
    pub length_unit: String,
    /// Unit of the inputs.
    pub input_unit: String,
    /// Continuous-time model.
    pub model: StateSpace,
    /// One per column of `B`.
    pub inputs: Vec<InputSpec>,
    /// One per row of `C`.
    pub outputs: Vec<OutputSpec>,
    /// Sim-plant settings.
    pub sim: SimSettings,
}

/// What is wrong with a plant description.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "std", derive(thiserror::Error))]
pub enum PlantError {
    /// The TOML itself does not parse, or a key is unknown or of the wrong type.
    #[cfg_attr(feature = "std", error("{0}"))]
    Syntax(String),
    /// A key holds a value outside what is allowed.
    #[cfg_attr(feature = "std", error("`{key}` = {value}: {allowed}"))]
    Invalid {
        /// Dotted key, e.g. `model.a` or `input[1].limit`.
        key: String,
        /// The offending value as written.
        value: String,
        /// What is allowed.
        allowed: String,
    },
}

fn invalid(key: impl ToString, value: impl ToString, allowed: impl ToString) -> PlantError {
    PlantError::Invalid {
        key: key.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

impl PlantDescription {
    /// States, inputs, outputs.
    pub fn dims(&self) -> (usize, usize, usize) {
        (self.model.n(), self.model.m(), self.model.p())
    }

    /// Check dimensions, finiteness and ranges. Called by every loader;
    /// call it again after changing a description in code.
    pub fn validate(&self) -> Result<(), PlantError> {
        let (n, m, p) = self.dims();
        if n == 0 || n > MAX_STATES {
            return Err(invalid(
                "model.a",
                alloc::format!("{n} x {n}"),
                alloc::format!("1 to {MAX_STATES} states (square)"),
            ));
        }
        if self.model.a.ncols() != n {
            return Err(invalid(
                "model.a",
                alloc::format!("{} x {}", n, self.model.a.ncols()),
                "a square matrix",
            ));
        }
        if self.model.b.nrows() != n || m == 0 || m > MAX_AXES {
            return Err(invalid(
                "model.b",
                alloc::format!("{} x {}", self.model.b.nrows(), m),
                alloc::format!("{n} rows (one per state) and 1 to {MAX_AXES} columns"),
            ));
        }
        if self.model.c.ncols() != n || p == 0 || p > MAX_AXES {
            return Err(invalid(
                "model.c",
                alloc::format!("{} x {}", p, self.model.c.ncols()),
                alloc::format!("1 to {MAX_AXES} rows and {n} columns (one per state)"),
            ));
        }
        if self.model.d.nrows() != p || self.model.d.ncols() != m {
            return Err(invalid(
                "model.d",
                alloc::format!("{} x {}", self.model.d.nrows(), self.model.d.ncols()),
                alloc::format!("{p} x {m} (outputs x inputs)"),
            ));
        }
        for (key, mat) in [
            ("model.a", &self.model.a),
            ("model.b", &self.model.b),
            ("model.c", &self.model.c),
            ("model.d", &self.model.d),
        ] {
            if let Some((i, v)) = mat.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(invalid(
                    alloc::format!("{key} (entry {i}, column-major)"),
                    v,
                    "finite numbers",
                ));
            }
        }
        if self.inputs.len() != m {
            return Err(invalid(
                "input",
                alloc::format!("{} tables", self.inputs.len()),
                alloc::format!("one [[input]] per column of model.b ({m})"),
            ));
        }
        if self.outputs.len() != p {
            return Err(invalid(
                "output",
                alloc::format!("{} tables", self.outputs.len()),
                alloc::format!("one [[output]] per row of model.c ({p})"),
            ));
        }
        for (i, inp) in self.inputs.iter().enumerate() {
            if !(inp.limit.is_finite() && inp.limit > 0.0) {
                return Err(invalid(
                    alloc::format!("input[{i}].limit"),
                    inp.limit,
                    "a finite number > 0",
                ));
            }
        }
        for (i, out) in self.outputs.iter().enumerate() {
            // Counts are i64 and positions count x resolution in f64: below
            // 1e-15 of the unit a metre of travel overflows the f64 mantissa
            // (2^53 counts) and a kilometre the count itself.
            if !(out.resolution.is_finite() && (1e-15..=1e3).contains(&out.resolution)) {
                return Err(invalid(
                    alloc::format!("output[{i}].resolution"),
                    out.resolution,
                    "1e-15 to 1e3 (length unit per count; below 1e-15 the count of a \
                     metre of travel cannot be represented exactly)",
                ));
            }
            if let Some(v) = out.max_velocity
                && !(v.is_finite() && v > 0.0)
            {
                return Err(invalid(
                    alloc::format!("output[{i}].max-velocity"),
                    v,
                    "a finite number > 0 (length unit per second), or absent",
                ));
            }
        }
        let s = &self.sim;
        // Each frame is one wake-up of the plant's real-time thread: Linux
        // keeps a period of 10 us at best (wake latencies of 20-100 us are
        // common on a VM), and a 1 kHz loop then reads 100 frames a tick, well
        // inside the encoder service's buffer. At 1e6 Hz every frame overran.
        if !(s.frame_rate_hz.is_finite() && (10.0..=MAX_FRAME_RATE_HZ).contains(&s.frame_rate_hz)) {
            return Err(invalid(
                "sim.frame-rate-hz",
                s.frame_rate_hz,
                "10 to 1e5 (one frame is one wake-up of the plant's real-time thread; \
                 10 us is the shortest period Linux keeps)",
            ));
        }
        if !(s.position_noise.is_finite() && s.position_noise >= 0.0) {
            return Err(invalid(
                "sim.position-noise",
                s.position_noise,
                "a finite number >= 0",
            ));
        }
        if !(s.noise_correlation_s.is_finite() && s.noise_correlation_s > 0.0) {
            return Err(invalid(
                "sim.noise-correlation-s",
                s.noise_correlation_s,
                "a finite number > 0",
            ));
        }
        if !(s.timestamp_jitter_ns.is_finite() && s.timestamp_jitter_ns >= 0.0) {
            return Err(invalid(
                "sim.timestamp-jitter-ns",
                s.timestamp_jitter_ns,
                "a finite number >= 0",
            ));
        }
        if !(s.input_disturbance.is_finite() && s.input_disturbance >= 0.0) {
            return Err(invalid(
                "sim.input-disturbance",
                s.input_disturbance,
                "a finite number >= 0 (input unit)",
            ));
        }
        if !(s.input_disturbance_correlation_s.is_finite()
            && (1.0e-5..=1.0e3).contains(&s.input_disturbance_correlation_s))
        {
            return Err(invalid(
                "sim.input-disturbance-correlation-s",
                s.input_disturbance_correlation_s,
                "1e-5 to 1e3 seconds",
            ));
        }
        if !(s.watchdog_ms.is_finite() && s.watchdog_ms > 0.0) {
            return Err(invalid(
                "sim.watchdog-ms",
                s.watchdog_ms,
                "a finite number > 0",
            ));
        }
        if !(s.initial_state.is_empty() || s.initial_state.len() == n) {
            return Err(invalid(
                "sim.initial-state",
                alloc::format!("{} entries", s.initial_state.len()),
                alloc::format!("absent or {n} entries"),
            ));
        }
        if let Some(v) = s.initial_state.iter().find(|v| !v.is_finite()) {
            return Err(invalid("sim.initial-state", v, "finite numbers"));
        }
        Ok(())
    }

    /// Initial state as a vector (zeros when not given).
    pub fn initial_state(&self) -> nalgebra::DVector<f64> {
        if self.sim.initial_state.is_empty() {
            nalgebra::DVector::zeros(self.model.n())
        } else {
            nalgebra::DVector::from_column_slice(&self.sim.initial_state)
        }
    }
}

#[cfg(feature = "std")]
mod file {
    //! The serde form of the file; converted to [`PlantDescription`] and
    //! validated in one place.
    use super::*;
    use serde::Deserialize;

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields, rename_all = "kebab-case")]
    struct PlantFile {
        name: String,
        #[serde(default = "default_length_unit")]
        length_unit: String,
        #[serde(default = "default_input_unit")]
        input_unit: String,
        model: ModelFile,
        input: Vec<InputFile>,
        output: Vec<OutputFile>,
        #[serde(default)]
        sim: SimFile,
    }

    fn default_length_unit() -> String {
        "m".into()
    }
    fn default_input_unit() -> String {
        "V".into()
    }

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields, rename_all = "kebab-case")]
    struct ModelFile {
        a: Vec<Vec<f64>>,
        b: Vec<Vec<f64>>,
        c: Vec<Vec<f64>>,
        #[serde(default)]
        d: Option<Vec<Vec<f64>>>,
    }

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields, rename_all = "kebab-case")]
    struct InputFile {
        name: String,
        limit: f64,
    }

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields, rename_all = "kebab-case")]
    struct OutputFile {
        name: String,
        resolution: f64,
        #[serde(default)]
        max_velocity: Option<f64>,
    }

    #[derive(Deserialize)]
    #[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
    struct SimFile {
        frame_rate_hz: f64,
        position_noise: f64,
        noise_correlation_s: f64,
        timestamp_jitter_ns: f64,
        input_disturbance: f64,
        input_disturbance_correlation_s: f64,
        seed: u64,
        watchdog_ms: f64,
        initial_state: Vec<f64>,
    }

    impl Default for SimFile {
        fn default() -> Self {
            let d = SimSettings::default();
            Self {
                frame_rate_hz: d.frame_rate_hz,
                position_noise: d.position_noise,
                noise_correlation_s: d.noise_correlation_s,
                timestamp_jitter_ns: d.timestamp_jitter_ns,
                input_disturbance: d.input_disturbance,
                input_disturbance_correlation_s: d.input_disturbance_correlation_s,
                seed: d.seed,
                watchdog_ms: d.watchdog_ms,
                initial_state: d.initial_state,
            }
        }
    }

    fn matrix(
        key: &str,
        rows: &[Vec<f64>],
        cols_if_empty: usize,
    ) -> Result<DMatrix<f64>, PlantError> {
        let ncols = rows.first().map_or(cols_if_empty, Vec::len);
        for (i, r) in rows.iter().enumerate() {
            if r.len() != ncols {
                return Err(invalid(
                    alloc::format!("{key} row {i}"),
                    alloc::format!("{} entries", r.len()),
                    alloc::format!("{ncols} entries, like row 0"),
                ));
            }
        }
        Ok(DMatrix::from_fn(rows.len(), ncols, |i, j| rows[i][j]))
    }

    impl PlantDescription {
        /// Parse and validate a plant description.
        pub fn from_toml_str(text: &str) -> Result<Self, PlantError> {
            let f: PlantFile =
                toml::from_str(text).map_err(|e| PlantError::Syntax(e.to_string()))?;
            let a = matrix("model.a", &f.model.a, 0)?;
            let b = matrix("model.b", &f.model.b, 0)?;
            let c = matrix("model.c", &f.model.c, a.nrows())?;
            let d = match &f.model.d {
                Some(d) => matrix("model.d", d, b.ncols())?,
                None => DMatrix::zeros(c.nrows(), b.ncols()),
            };
            let desc = PlantDescription {
                name: f.name,
                length_unit: f.length_unit,
                input_unit: f.input_unit,
                model: StateSpace { a, b, c, d },
                inputs: f
                    .input
                    .into_iter()
                    .map(|i| InputSpec {
                        name: i.name,
                        limit: i.limit,
                    })
                    .collect(),
                outputs: f
                    .output
                    .into_iter()
                    .map(|o| OutputSpec {
                        name: o.name,
                        resolution: o.resolution,
                        max_velocity: o.max_velocity,
                    })
                    .collect(),
                sim: SimSettings {
                    frame_rate_hz: f.sim.frame_rate_hz,
                    position_noise: f.sim.position_noise,
                    noise_correlation_s: f.sim.noise_correlation_s,
                    timestamp_jitter_ns: f.sim.timestamp_jitter_ns,
                    input_disturbance: f.sim.input_disturbance,
                    input_disturbance_correlation_s: f.sim.input_disturbance_correlation_s,
                    seed: f.sim.seed,
                    watchdog_ms: f.sim.watchdog_ms,
                    initial_state: f.sim.initial_state,
                },
            };
            desc.validate()?;
            Ok(desc)
        }

        /// Read, parse and validate a plant description file. Errors name
        /// the file.
        pub fn from_file(path: &std::path::Path) -> Result<Self, PlantFileError> {
            let text = std::fs::read_to_string(path).map_err(|e| PlantFileError::Io {
                path: path.display().to_string(),
                reason: e.to_string(),
            })?;
            Self::from_toml_str(&text).map_err(|e| PlantFileError::Plant {
                path: path.display().to_string(),
                source: e,
            })
        }
    }

    /// A plant description file could not be used.
    #[derive(Debug, Clone, PartialEq, thiserror::Error)]
    pub enum PlantFileError {
        /// The file could not be read.
        #[error("cannot read plant description {path}: {reason}")]
        Io {
            /// The file.
            path: String,
            /// What the OS said.
            reason: String,
        },
        /// The file's content is wrong.
        #[error("plant description {path}: {source}")]
        Plant {
            /// The file.
            path: String,
            /// What is wrong.
            source: PlantError,
        },
    }
}

#[cfg(feature = "std")]
pub use file::PlantFileError;

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;

    const MASS: &str = r#"
        name = "mass"
        [model]
        a = [[0.0, 1.0], [0.0, 0.0]]
        b = [[0.0], [2.0]]
        c = [[1.0, 0.0]]
        [[input]]
        name = "u"
        limit = 1.0
        [[output]]
        name = "x"
        resolution = 1e-6
    "#;

    #[test]
    fn parses_and_discretises_a_double_integrator_exactly() {
        let p = PlantDescription::from_toml_str(MASS).unwrap();
        assert_eq!(p.dims(), (2, 1, 1));
        let d = p.model.zoh(0.1);
        // Double integrator with gain 2: Ad = [[1, T], [0, 1]], Bd = 2 [T^2/2, T].
        assert!((d.ad[(0, 1)] - 0.1).abs() < 1e-15);
        assert!((d.bd[(0, 0)] - 0.01).abs() < 1e-15);
        assert!((d.bd[(1, 0)] - 0.2).abs() < 1e-15);
        assert_eq!(p.sim, SimSettings::default());
    }

    #[test]
    fn errors_name_the_key_value_and_range() {
        let e = PlantDescription::from_toml_str(&MASS.replace("limit = 1.0", "limit = -1.0"))
            .unwrap_err();
        let msg = std::format!("{e}");
        assert!(
            msg.contains("input[0].limit") && msg.contains("-1") && msg.contains("> 0"),
            "{msg}"
        );
        let e = PlantDescription::from_toml_str(&MASS.replace("c = [[1.0, 0.0]]", "c = [[1.0]]"))
            .unwrap_err();
        assert!(std::format!("{e}").contains("model.c"), "{e}");
        let e = PlantDescription::from_toml_str(
            &MASS.replace("name = \"mass\"", "name = \"mass\"\nbogus = 1"),
        )
        .unwrap_err();
        assert!(std::format!("{e}").contains("bogus"), "{e}");
        let e =
            PlantDescription::from_toml_str(&std::format!("{MASS}\n[sim]\nframe-rate-hz = 1.0\n"))
                .unwrap_err();
        assert!(std::format!("{e}").contains("sim.frame-rate-hz"), "{e}");
        // Finding 13 of the fault issue: 1e6 Hz frames all overran.
        let e =
            PlantDescription::from_toml_str(&std::format!("{MASS}\n[sim]\nframe-rate-hz = 1e6\n"))
                .unwrap_err();
        let msg = std::format!("{e}");
        assert!(
            msg.contains("sim.frame-rate-hz") && msg.contains("1e5"),
            "{msg}"
        );
        let with = |v: &str| {
            PlantDescription::from_toml_str(&MASS.replace(
                "resolution = 1e-6",
                &std::format!("resolution = 1e-6\nmax-velocity = {v}"),
            ))
        };
        assert_eq!(with("0.05").unwrap().outputs[0].max_velocity, Some(0.05));
        let msg = std::format!("{}", with("-1.0").unwrap_err());
        assert!(
            msg.contains("output[0].max-velocity") && msg.contains("> 0"),
            "{msg}"
        );
    }
}
