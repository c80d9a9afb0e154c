//! `tools arm`: re-arm a controller whose loop latched a fault.
//!
//! The controller leaves its fault state (zero output with `SAFE_STOP`) only
//! on request, and only once the fault's cause is gone (see the controller's
//! `daemon::core`). `tools arm` notifies `<domain>/controller/arm`, then
//! watches the telemetry until the loop answers: re-armed (the re-arm
//! counter moved and no fault is latched), or still faulted because the
//! cause is not gone (no recent valid frames, the plant's fault flag, a
//! stage not yet at rest: the request is refused and says so). Exit
//! codes: 0 re-armed, 1 not re-armed (still faulted, or no fault to re-arm),
//! 2 usage, 3 no controller answering in the domain.

use std::time::{Duration, Instant};

use shared_msgs::ipc::Bus;
use shared_msgs::{Domain, ServiceKind, Telemetry, fault_codes, status_bits};

/// `tools arm` arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct ArmArgs {
    /// Bus domain of the run to re-arm.
    #[arg(long, default_value = Domain::DEFAULT)]
    pub domain: String,
    /// How long to wait for the loop's answer, s.
    #[arg(
        long,
        default_value_t = 2.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub timeout: f64,
}

/// What the loop answered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArmOutcome {
    /// Re-armed at this tick.
    Rearmed {
        /// Tick of the first sample after the re-arm.
        tick: u64,
        /// The fault that was latched.
        fault: u32,
    },
    /// Still faulted: the cause is not gone.
    StillFaulted {
        /// The latched fault.
        fault: u32,
    },
    /// No fault was latched: nothing to re-arm.
    NotFaulted,
}

/// Why `tools arm` could not ask.
#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    /// A flag is out of range.
    #[error(transparent)]
    Flag(#[from] crate::FlagError),
    /// The bus could not be opened.
    #[error(transparent)]
    Ipc(#[from] shared_msgs::ipc::IpcError),
    /// The domain name is not valid.
    #[error(transparent)]
    Domain(#[from] shared_msgs::DomainError),
    /// Nobody publishes telemetry in the domain.
    #[error(
        "no controller telemetry in domain {domain:?} within {seconds} s: is a controller running there?"
    )]
    NoController {
        /// Domain.
        domain: String,
        /// The timeout.
        seconds: f64,
    },
}

/// Ask the loop of `domain` to re-arm and wait up to `timeout` for its answer.
pub fn arm(domain: &Domain, timeout: Duration) -> Result<ArmOutcome, ArmError> {
    shared_msgs::ipc::quiet_logs();
    let bus = Bus::new(domain, "tools-arm")?;
    let telemetry = bus.telemetry_subscriber()?;
    let notifier = bus.notifier(ServiceKind::Arm)?;
    let start = Instant::now();
    let no_controller = || ArmError::NoController {
        domain: domain.to_string(),
        seconds: timeout.as_secs_f64(),
    };
    let newest = || -> Option<Telemetry> {
        let mut last = None;
        while let Ok(Some(s)) = telemetry.receive() {
            last = Some(*s);
        }
        last
    };
    // The loop's state before the request.
    let before = loop {
        if let Some(t) = newest() {
            break t;
        }
        if start.elapsed() > timeout {
            return Err(no_controller());
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    if before.status & status_bits::FAULT == 0 {
        return Ok(ArmOutcome::NotFaulted);
    }
    let _ = notifier.notify();
    // The loop honours the request at its next tick; a few ticks later the
    // answer is in the telemetry either way.
    let asked_at = Instant::now();
    let mut last = before;
    while start.elapsed() <= timeout {
        if let Some(t) = newest() {
            last = t;
            if t.rearms > before.rearms && t.status & status_bits::FAULT == 0 {
                return Ok(ArmOutcome::Rearmed {
                    tick: t.tick,
                    fault: before.fault,
                });
            }
            if t.tick > before.tick + 20 && asked_at.elapsed() > Duration::from_millis(50) {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    if last.status & status_bits::FAULT != 0 {
        Ok(ArmOutcome::StillFaulted { fault: last.fault })
    } else {
        Ok(ArmOutcome::Rearmed {
            tick: last.tick,
            fault: before.fault,
        })
    }
}

/// `tools arm`: print the answer; `Ok(false)` if not re-armed.
pub fn run(args: &ArmArgs) -> Result<bool, ArmError> {
    if !(args.timeout.is_finite() && args.timeout > 0.0 && args.timeout <= 3600.0) {
        return Err(crate::FlagError {
            flag: "timeout",
            value: args.timeout.to_string(),
            allowed: "seconds, more than 0, at most 3600",
        }
        .into());
    }
    let domain = Domain::new(&args.domain)?;
    match arm(&domain, Duration::from_secs_f64(args.timeout))? {
        ArmOutcome::Rearmed { tick, fault } => {
            println!(
                "re-armed at tick {tick} (the fault was {}): the loop starts over from the \
                 measured position",
                fault_codes::name(fault)
            );
            Ok(true)
        }
        ArmOutcome::StillFaulted { fault } => {
            eprintln!(
                "not re-armed: fault {} is still latched because its cause is not gone \
                 (no recent valid frames, the plant still flags a fault, or the stage has \
                 not come to rest); fix the cause and arm again",
                fault_codes::name(fault)
            );
            Ok(false)
        }
        ArmOutcome::NotFaulted => {
            eprintln!("nothing to re-arm: the loop in domain {domain} has no fault latched");
            Ok(false)
        }
    }
}
