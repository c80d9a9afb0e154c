//! `tools identify`: from an excitation run to a validated plant file and a
//! proposed feedback.
//!
//! 1. **Run.** The real controller runs the identification governor
//!    ([`controller::identify`]: hold the start position, add a PRBS, chirp
//!    or multisine to every input) against sim-plant or the user's bridge
//!    (`tools launch` underneath: the real processes and services), and
//!    records its telemetry. Open loop (the default) the feedback gains are
//!    zero and the excitation is the whole command; `--closed-loop` keeps
//!    the feedback of `--controller` (a low-gain loop that holds the stage:
//!    what a stage with a negative spring needs) and adds the excitation at
//!    the input. The travel window (`--window`, half-width around the start)
//!    is the loop's following-error guard: leaving it latches the fault
//!    `following_error` and the loop drives zero.
//! 2. **Fit.** A discrete model by PO-MOESP subspace identification
//!    ([`fit`]) on the first 70 % of the excitation; the order (unless
//!    `--order`) is the one with the best fit on the last 30 %. In closed
//!    loop the joint input-output method ([`fit::closed_loop`]): the
//!    excitation `r` is uncorrelated with the noise, so the map from `r` to
//!    `[y; u]` is identified open loop and the plant recovered from it,
//!    which is consistent where a direct fit of `u -> y` is biased by the
//!    feedback of the noise. The discrete model is converted to continuous
//!    time by the inverse of the zero-order hold ([`fit::d2c`]), refused
//!    (with the pole) where no real continuous equivalent exists.
//! 3. **Validate.** Fit percentage (normalised RMS) on the held-out 30 %;
//!    the model's frequency response against a Welch H1 estimate with
//!    coherence ([`spectral`]; closed loop from `r`: `G = S_yr S_ur^-1`),
//!    printed as a table and drawn as Bode plots (`--plots`).
//! 4. **Propose.** PID gains per control axis for the highest crossover
//!    (or `--crossover`) with 45 degrees phase and 6 dB gain margin on the
//!    identified model, the discrete loop's margins and closed-loop
//!    eigenvalues checked ([`tune`]).
//! 5. **Write** `--out STAGE.toml` (the plant file with the identified
//!    model, a comment header saying when, how and how well) and
//!    `STAGE.controller.toml` beside it, which `tools launch --plant
//!    STAGE.toml` and `tools experiment subcount --plant STAGE.toml` pick
//!    up. The run's own files (configurations, recording, report) stay in
//!    `STAGE.identify/`.
//!
//! The plant file given with `--plant` needs its inputs (limits), outputs
//! (resolutions) and `[sim]` (the frame rate); its `[model]` may be left out
//! for a bridge (sim-plant needs one to emulate a stage) and is never read
//! by the fit.

pub mod fit;
pub mod spectral;
pub mod tune;
pub mod write;

mod run;

pub use run::{IdentifyArgs, IdentifyError, run};
