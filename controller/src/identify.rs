//! The identification governor (`governor.kind = "identify"`,
//! `[governor.identify]`): holds the start position and adds an excitation
//! to every plant input, for `tools identify` to fit a model of the stage
//! from what the loop recorded.
//!
//! The reference holds the position the stage had at the start, so the
//! loop's following-error guard (`loop.following-error`) is a travel window
//! around it: leaving it latches the fault `following_error` and the loop
//! drives zero (the safe output). With zero feedback gains the excitation
//! is the whole command (open loop); with a stabilising feedback it is
//! added at the plant input (closed loop, what a stage with a negative
//! spring needs), and `tools identify` uses it as the instrument.
//!
//! The excitation is a pure function of the settings and the tick count
//! since the start ([`Excitation::value`]), so `tools identify` computes
//! the very samples the loop added from the recording's `path_param`
//! column (seconds since the start, in whole periods). Each input gets its
//! own signal, uncorrelated with the others, so that a multi-input stage is
//! identified from one run:
//!
//! * `prbs`: a random binary signal (`+-amplitude`), a new value drawn
//!   every `hold` ticks, `hold = max(1, round(rate / (2.5 hi)))`, so its
//!   power is flat to about `hi` (a binary signal held for `Tc` has its
//!   first spectral null at `1/Tc`); each input from its own seed;
//! * `chirp`: a logarithmic sweep from `lo` to `hi`; the inputs take turns,
//!   input `i` sweeping in the `i`-th of `m` equal slices (the others are
//!   zero then), so they never overlap; in two rounds, over the first
//!   [`CHIRP_FIRST_ROUND`] of the duration and over the rest, so that the
//!   stretch `tools identify` fits on and the one it validates on each hold
//!   a sweep of every input;
//! * `multisine`: up to [`MAX_LINES`] sines on a logarithmic grid of `lo` to
//!   `hi` (rounded to whole cycles of the duration), the lines dealt to the
//!   inputs in turn so no two inputs share a frequency, Schroeder phases
//!   (a low crest factor), scaled so the peak is `amplitude`.
//!
//! The first `settle-s` hold the position with no excitation (a closed loop
//! settles, a recording gets its resting start), and after `duration-s` of
//! excitation the governor holds again with `done` set.

use serde::Deserialize;
use shared_msgs::MAX_AXES;
use shared_msgs::plant::PlantDescription;

use crate::estimator::Estimate;
use crate::governor::{Governor, Setpoint};
use crate::validate::{Checked, Invalid, check, non_negative};

/// Most sines of a multisine, over all inputs.
pub const MAX_LINES: usize = 64;

/// Share of the duration the chirp's first round takes (module docs): the
/// share `tools identify` fits on, the rest validates, so each holds a sweep
/// of every input.
pub const CHIRP_FIRST_ROUND: f64 = 0.7;

/// The excitation signal.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Signal {
    /// Random binary, flat to the band's upper edge.
    #[default]
    Prbs,
    /// Logarithmic sweep, the inputs in turn.
    Chirp,
    /// Sum of sines on a logarithmic grid, distinct lines per input.
    Multisine,
}

impl Signal {
    /// The name in configs and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Prbs => "prbs",
            Self::Chirp => "chirp",
            Self::Multisine => "multisine",
        }
    }
}

/// `[governor.identify]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields, rename_all = "kebab-case")]
pub struct IdentifyConfig {
    /// Signal.
    pub signal: Signal,
    /// Peak amplitude per plant input, the input's unit (one value for all,
    /// or one per input); at most the input's limit.
    pub amplitude: Vec<f64>,
    /// Band, Hz: `[lo, hi]`, `0 < lo < hi <=` half the loop rate.
    pub band: [f64; 2],
    /// Excitation time, s.
    pub duration_s: f64,
    /// Hold before the excitation starts, s.
    pub settle_s: f64,
    /// Seed of the random binary signal.
    pub seed: u64,
}

impl Default for IdentifyConfig {
    fn default() -> Self {
        Self {
            signal: Signal::Prbs,
            amplitude: Vec::new(),
            band: [1.0, 100.0],
            duration_s: 10.0,
            settle_s: 0.2,
            seed: 1,
        }
    }
}

impl IdentifyConfig {
    /// Every check that needs no plant (keys relative to
    /// `[governor.identify]`).
    pub fn validate(&self) -> Checked {
        let [lo, hi] = self.band;
        check(
            lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi,
            "band",
            format!("{:?}", self.band),
            "[lo, hi] in Hz with 0 < lo < hi",
        )?;
        check(
            self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= 3600.0,
            "duration-s",
            self.duration_s,
            "more than 0 and at most 3600 s",
        )?;
        non_negative("settle-s", self.settle_s)?;
        for (i, a) in self.amplitude.iter().enumerate() {
            non_negative(&format!("amplitude[{i}]"), *a)?;
        }
        Ok(())
    }

    /// The amplitude of input `i` (the last given for inputs past the list).
    fn amplitude(&self, i: usize) -> Option<f64> {
        self.amplitude.get(i).or(self.amplitude.last()).copied()
    }
}

/// One multisine line.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Line {
    input: usize,
    /// rad per tick.
    omega: f64,
    phase: f64,
}

/// The excitation: a pure function of the tick count since its start.
#[derive(Clone, Debug)]
pub struct Excitation {
    signal: Signal,
    m: usize,
    amplitude: [f64; MAX_AXES],
    /// Ticks of excitation.
    ticks: u64,
    /// PRBS: ticks per value.
    hold: u64,
    seed: u64,
    /// Chirp: band in rad per tick.
    band: [f64; 2],
    lines: heapless::Vec<Line, MAX_LINES>,
    /// Multisine: 1 / peak of the unit-amplitude sum, per input.
    scale: [f64; MAX_AXES],
}

/// splitmix64 of `x`.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Excitation {
    /// The excitation of `cfg` for a plant with `m` inputs of `limits`, at
    /// `rate_hz` (keys of errors relative to `[governor.identify]`).
    pub fn new(cfg: &IdentifyConfig, limits: &[f64], rate_hz: f64) -> Result<Self, Invalid> {
        cfg.validate()?;
        let m = limits.len().min(MAX_AXES);
        let nyquist = rate_hz / 2.0;
        check(
            cfg.band[1] <= nyquist,
            "band",
            format!("{:?}", cfg.band),
            &format!("an upper edge at most half the loop rate ({nyquist} Hz)"),
        )?;
        let ticks = (cfg.duration_s * rate_hz).round() as u64;
        check(
            cfg.band[0] * cfg.duration_s >= 2.0,
            "band",
            format!("{:?}", cfg.band),
            &format!(
                "a lower edge of at least 2 cycles in duration-s = {} s (lo >= {} Hz)",
                cfg.duration_s,
                2.0 / cfg.duration_s
            ),
        )?;
        let mut amplitude = [0.0; MAX_AXES];
        for (i, l) in limits.iter().take(m).enumerate() {
            let a = cfg.amplitude(i).unwrap_or(0.1 * l);
            check(
                a <= *l,
                &format!("amplitude[{i}]"),
                a,
                &format!("at most input {i}'s limit, {l}"),
            )?;
            amplitude[i] = a;
        }
        let w = |f: f64| 2.0 * core::f64::consts::PI * f / rate_hz;
        let mut e = Self {
            signal: cfg.signal,
            m,
            amplitude,
            ticks,
            hold: ((rate_hz / (2.5 * cfg.band[1])).round() as u64).max(1),
            seed: cfg.seed,
            band: [w(cfg.band[0]), w(cfg.band[1])],
            lines: heapless::Vec::new(),
            scale: [1.0; MAX_AXES],
        };
        if cfg.signal == Signal::Multisine {
            e.plan_lines(cfg, rate_hz);
        }
        Ok(e)
    }

    /// Lines on a log grid of whole cycles of the duration, dealt in turn,
    /// Schroeder phases per input, scaled to a unit peak.
    fn plan_lines(&mut self, cfg: &IdentifyConfig, rate_hz: f64) {
        let df = 1.0 / cfg.duration_s;
        let (lo, hi) = (
            (cfg.band[0] / df).ceil() as u64,
            (cfg.band[1] / df).floor() as u64,
        );
        let n = MAX_LINES.min((hi - lo + 1) as usize).max(1);
        let mut last = 0;
        for j in 0..n {
            let f = if n == 1 {
                lo as f64
            } else {
                lo as f64 * (hi as f64 / lo as f64).powf(j as f64 / (n - 1) as f64)
            };
            let h = (f.round() as u64).max(last + 1);
            if h > hi {
                break;
            }
            last = h;
            let _ = self.lines.push(Line {
                input: self.lines.len() % self.m.max(1),
                omega: 2.0 * core::f64::consts::PI * h as f64 * df / rate_hz,
                phase: 0.0,
            });
        }
        for i in 0..self.m {
            let count = self.lines.iter().filter(|l| l.input == i).count() as f64;
            let mut j = 0.0;
            for l in self.lines.iter_mut().filter(|l| l.input == i) {
                j += 1.0;
                l.phase = -core::f64::consts::PI * j * (j - 1.0) / count.max(1.0);
            }
        }
        let mut peak = [0.0f64; MAX_AXES];
        let mut v = [0.0; MAX_AXES];
        for t in 0..self.ticks {
            self.unit(t, &mut v);
            for i in 0..self.m {
                peak[i] = peak[i].max(v[i].abs());
            }
        }
        for i in 0..self.m {
            self.scale[i] = if peak[i] > 0.0 { 1.0 / peak[i] } else { 0.0 };
        }
    }

    /// The unscaled multisine at tick `t`.
    fn unit(&self, t: u64, out: &mut [f64; MAX_AXES]) {
        *out = [0.0; MAX_AXES];
        for l in &self.lines {
            out[l.input] += (l.omega * t as f64 + l.phase).sin();
        }
    }

    /// The multisine's frequencies on input `i`, Hz, at `rate_hz` (empty
    /// for the other signals).
    pub fn lines_hz(&self, i: usize, rate_hz: f64) -> Vec<f64> {
        self.lines
            .iter()
            .filter(|l| l.input == i)
            .map(|l| l.omega * rate_hz / (2.0 * core::f64::consts::PI))
            .collect()
    }

    /// The signal.
    pub fn signal(&self) -> Signal {
        self.signal
    }

    /// Ticks of excitation.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Plant inputs.
    pub fn inputs(&self) -> usize {
        self.m
    }

    /// The excitation at tick `t` of it (0 before, and from `ticks()` on)
    /// per input, into `out` (at least `inputs()` long).
    pub fn value(&self, t: u64, out: &mut [f64]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        if t >= self.ticks {
            return;
        }
        match self.signal {
            Signal::Prbs => {
                let draw = t / self.hold;
                for (i, o) in out.iter_mut().take(self.m).enumerate() {
                    let bit = mix(mix(self.seed ^ ((i as u64) << 56)) ^ draw) >> 63;
                    *o = if bit == 1 {
                        self.amplitude[i]
                    } else {
                        -self.amplitude[i]
                    };
                }
            }
            Signal::Chirp => {
                // Two rounds (module docs), each input in turn in each.
                let first = (self.ticks as f64 * CHIRP_FIRST_ROUND).round() as u64;
                let (start, round) = if t < first {
                    (0, first)
                } else {
                    (first, self.ticks - first)
                };
                let slice = (round / self.m.max(1) as u64).max(1);
                let i = (((t - start) / slice) as usize).min(self.m.saturating_sub(1));
                let tau = (t - start - i as u64 * slice) as f64;
                let len = slice as f64;
                let [w0, w1] = self.band;
                // Phase of a log sweep: w(tau) = w0 (w1/w0)^(tau/len).
                let k = (w1 / w0).ln() / len;
                let phase = w0 * ((k * tau).exp() - 1.0) / k;
                if let Some(o) = out.get_mut(i) {
                    *o = self.amplitude[i] * phase.sin();
                }
            }
            Signal::Multisine => {
                let mut v = [0.0; MAX_AXES];
                self.unit(t, &mut v);
                for (i, o) in out.iter_mut().take(self.m).enumerate() {
                    *o = self.amplitude[i] * self.scale[i] * v[i];
                }
            }
        }
    }
}

/// The identification governor (module docs).
#[derive(Clone, Debug)]
pub struct Identify {
    excitation: Excitation,
    settle: u64,
    period_s: f64,
    origin: [f64; MAX_AXES],
    start_tick: Option<u64>,
}

impl Identify {
    /// The governor of `cfg` for `plant` at `rate_hz`.
    pub fn new(
        cfg: &IdentifyConfig,
        plant: &PlantDescription,
        rate_hz: f64,
    ) -> Result<Self, Invalid> {
        let limits: Vec<f64> = plant.inputs.iter().map(|i| i.limit).collect();
        Ok(Self {
            excitation: Excitation::new(cfg, &limits, rate_hz)?,
            settle: (cfg.settle_s * rate_hz).round() as u64,
            period_s: 1.0 / rate_hz,
            origin: [0.0; MAX_AXES],
            start_tick: None,
        })
    }
}

impl Governor for Identify {
    fn name(&self) -> &'static str {
        "identify"
    }

    fn reset(&mut self, _t_ns: u64, estimate: &Estimate) {
        self.origin = estimate.position;
        self.start_tick = None;
    }

    fn step(&mut self, tick: u64, _t_ns: u64, _estimate: &Estimate, out: &mut Setpoint) {
        let start = *self.start_tick.get_or_insert(tick);
        let k = tick.saturating_sub(start);
        let mut ff = [0.0; MAX_AXES];
        let t = k.checked_sub(self.settle);
        if let Some(t) = t {
            self.excitation.value(t, &mut ff);
        }
        *out = Setpoint {
            position: self.origin,
            feedforward: ff,
            // Seconds of excitation (negative while settling), whole periods:
            // `tools identify` recomputes the excitation from it.
            path_param: (k as f64 - self.settle as f64) * self.period_s,
            done: t.is_some_and(|t| t >= self.excitation.ticks()),
            ..Setpoint::default()
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(signal: Signal) -> IdentifyConfig {
        IdentifyConfig {
            signal,
            amplitude: vec![0.5, 0.25],
            band: [2.0, 50.0],
            duration_s: 2.0,
            ..IdentifyConfig::default()
        }
    }

    fn samples(e: &Excitation) -> Vec<[f64; 2]> {
        (0..e.ticks())
            .map(|t| {
                let mut v = [0.0; 2];
                e.value(t, &mut v);
                v
            })
            .collect()
    }

    fn corr(s: &[[f64; 2]]) -> f64 {
        let dot = |i: usize, j: usize| s.iter().map(|v| v[i] * v[j]).sum::<f64>();
        dot(0, 1) / (dot(0, 0) * dot(1, 1)).sqrt()
    }

    #[test]
    fn every_signal_stays_inside_its_amplitude_and_the_inputs_are_uncorrelated() {
        for signal in [Signal::Prbs, Signal::Chirp, Signal::Multisine] {
            let e = Excitation::new(&cfg(signal), &[1.0, 1.0], 1000.0).unwrap();
            assert_eq!(e.ticks(), 2000);
            let s = samples(&e);
            for (i, a) in [0.5, 0.25].into_iter().enumerate() {
                let peak = s.iter().map(|v| v[i].abs()).fold(0.0, f64::max);
                assert!(peak <= a + 1e-12, "{signal:?} input {i}: {peak}");
                assert!(peak > 0.9 * a, "{signal:?} input {i} reaches {peak} of {a}");
            }
            // 250 independent binary draws: |c| ~ 1/sqrt(250) = 0.06.
            let bound = if signal == Signal::Prbs { 0.2 } else { 0.05 };
            let c = corr(&s);
            assert!(c.abs() < bound, "{signal:?}: correlation {c}");
            // Pure function of the tick: twice the same.
            assert_eq!(s, samples(&e));
            let mut v = [1.0; 2];
            e.value(e.ticks(), &mut v);
            assert_eq!(v, [0.0; 2], "nothing after the end");
        }
        // The chirp sweeps every input in the fit share and again after it.
        let e = Excitation::new(&cfg(Signal::Chirp), &[1.0, 1.0], 1000.0).unwrap();
        let s = samples(&e);
        let cut = (2000.0 * CHIRP_FIRST_ROUND) as usize;
        for i in 0..2 {
            for part in [&s[..cut], &s[cut..]] {
                let active = part.iter().filter(|v| v[i] != 0.0).count();
                assert!(
                    active > part.len() / 3,
                    "input {i}: {active} of {}",
                    part.len()
                );
            }
        }
        // The multisine's lines per input are distinct and inside the band.
        let e = Excitation::new(&cfg(Signal::Multisine), &[1.0, 1.0], 1000.0).unwrap();
        let (a, b) = (e.lines_hz(0, 1000.0), e.lines_hz(1, 1000.0));
        assert!(a.len() > 10 && b.len() > 10, "{a:?} {b:?}");
        assert!(a.iter().all(|f| !b.iter().any(|g| (f - g).abs() < 1e-9)));
        assert!(a.iter().chain(&b).all(|f| (2.0..=50.0).contains(f)));
        // The PRBS holds its value 4 ticks at 1 kHz up to 100 Hz.
        let mut c = cfg(Signal::Prbs);
        c.band[1] = 100.0;
        let e = Excitation::new(&c, &[1.0, 1.0], 1000.0).unwrap();
        let s = samples(&e);
        assert!(s.chunks(4).all(|w| w.iter().all(|v| *v == w[0])));
        assert!(s.iter().filter(|v| v[0] > 0.0).count().abs_diff(1000) < 120);
    }

    #[test]
    fn bad_settings_name_the_key_and_the_governor_holds_then_excites_then_stops() {
        let e = Excitation::new(&cfg(Signal::Prbs), &[1.0, 0.2], 1000.0).unwrap_err();
        assert!(e.key == "amplitude[1]" && e.allowed.contains("0.2"), "{e}");
        let mut c = cfg(Signal::Prbs);
        c.band = [2.0, 600.0];
        let e = Excitation::new(&c, &[1.0, 1.0], 1000.0).unwrap_err();
        assert!(e.key == "band" && e.allowed.contains("500 Hz"), "{e}");
        c.band = [0.5, 50.0];
        let e = Excitation::new(&c, &[1.0, 1.0], 1000.0).unwrap_err();
        assert!(e.allowed.contains("2 cycles"), "{e}");
        c.band = [50.0, 5.0];
        assert_eq!(c.validate().unwrap_err().key, "band");

        let plant = PlantDescription::from_toml_str(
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
        .unwrap();
        let mut c = cfg(Signal::Multisine);
        c.settle_s = 0.01;
        let mut g = Identify::new(&c, &plant, 1000.0).unwrap();
        let mut est = Estimate::default();
        est.position[0] = 3e-6;
        g.reset(0, &est);
        let mut out = Setpoint::default();
        let mut seen = Vec::new();
        for tick in 100..100 + 10 + 2000 + 5 {
            g.step(tick, 0, &est, &mut out);
            assert_eq!(out.position[0], 3e-6, "holds the start");
            seen.push((out.path_param, out.feedforward[0], out.done));
        }
        assert!(seen[..10].iter().all(|s| s.1 == 0.0 && s.0 < 0.0 && !s.2));
        assert_eq!(seen[10].0, 0.0);
        let e = &g.excitation;
        for (k, s) in seen[10..2010].iter().enumerate() {
            let mut v = [0.0];
            e.value((s.0 * 1000.0).round() as u64, &mut v);
            assert_eq!((v[0], k as u64), (s.1, (s.0 * 1000.0).round() as u64));
        }
        assert!(seen[2010..].iter().all(|s| s.1 == 0.0 && s.2));
    }
}
