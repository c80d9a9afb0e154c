//! Service names under a domain prefix.
//!
//! Every service of one run lives under `<domain>/...` (default `motion`), so
//! two runs with different domains never see each other's messages. The
//! iceoryx2 set-up (feature `ipc`) also derives its file prefix from the
//! domain, so their shared-memory files are told apart and cleaned up apart.

use core::fmt::{self, Write};

/// Longest domain, in bytes.
pub const MAX_DOMAIN_LEN: usize = 48;

/// Longest service name this crate builds.
pub const MAX_SERVICE_NAME_LEN: usize = MAX_DOMAIN_LEN + 32;

/// The services of one run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServiceKind {
    /// `plant/encoder`: [`crate::EncoderFrame`], plant -> controller.
    Encoder,
    /// `controller/command`: [`crate::ActuatorCommand`], controller -> plant.
    Command,
    /// `controller/telemetry`: [`crate::Telemetry`], controller -> tools.
    Telemetry,
    /// `plant/truth`: [`crate::PlantTruth`], sim-plant -> tools and tests.
    Truth,
    /// `plant/heartbeat`: event, plant -> controller (liveness; in lockstep,
    /// "a frame is ready").
    Heartbeat,
    /// `controller/wake`: event, controller -> plant ("a command is ready";
    /// drives the plant in lockstep).
    CommandReady,
    /// `controller/arm`: event, tools -> controller: re-arm after a latched
    /// fault (`tools arm`); honoured only once the fault's cause is gone.
    Arm,
    /// `controller/dump`: [`crate::DumpRequest`], tools -> controller: write
    /// the trace buffer (the last seconds of the loop's inputs) to a file
    /// (`tools dump`).
    Dump,
}

impl ServiceKind {
    /// Every service, for set-up and clean-up loops.
    pub const ALL: [ServiceKind; 8] = [
        ServiceKind::Encoder,
        ServiceKind::Command,
        ServiceKind::Telemetry,
        ServiceKind::Truth,
        ServiceKind::Heartbeat,
        ServiceKind::CommandReady,
        ServiceKind::Arm,
        ServiceKind::Dump,
    ];

    /// The part after the domain.
    pub const fn suffix(self) -> &'static str {
        match self {
            ServiceKind::Encoder => "plant/encoder",
            ServiceKind::Command => "controller/command",
            ServiceKind::Telemetry => "controller/telemetry",
            ServiceKind::Truth => "plant/truth",
            ServiceKind::Heartbeat => "plant/heartbeat",
            ServiceKind::CommandReady => "controller/wake",
            ServiceKind::Arm => "controller/arm",
            ServiceKind::Dump => "controller/dump",
        }
    }
}

/// Why a domain was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DomainError {
    /// The domain is empty.
    Empty,
    /// Longer than [`MAX_DOMAIN_LEN`] bytes.
    TooLong,
    /// A character other than ASCII letters, digits, `-` and `_`.
    BadCharacter(char),
}

impl fmt::Display for DomainError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DomainError::Empty => write!(f, "the domain is empty; use letters, digits, '-' or '_'"),
            DomainError::TooLong => {
                write!(f, "the domain is longer than {MAX_DOMAIN_LEN} bytes")
            }
            DomainError::BadCharacter(c) => write!(
                f,
                "the domain contains {c:?}; allowed are ASCII letters, digits, '-' and '_'"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for DomainError {}

/// A validated domain prefix.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Domain(heapless::String<MAX_DOMAIN_LEN>);

impl Default for Domain {
    fn default() -> Self {
        Self::new(Self::DEFAULT).expect("the default domain is valid")
    }
}

impl Domain {
    /// The domain used when none is given.
    pub const DEFAULT: &'static str = "motion";

    /// Validate and copy `name`.
    pub fn new(name: &str) -> Result<Self, DomainError> {
        if name.is_empty() {
            return Err(DomainError::Empty);
        }
        if let Some(c) = name
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_'))
        {
            return Err(DomainError::BadCharacter(c));
        }
        let mut s = heapless::String::new();
        s.push_str(name).map_err(|_| DomainError::TooLong)?;
        Ok(Self(s))
    }

    /// The domain as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// `<domain>/<suffix>` for `kind`.
    pub fn service_name(&self, kind: ServiceKind) -> heapless::String<MAX_SERVICE_NAME_LEN> {
        let mut s = heapless::String::new();
        // Cannot fail: MAX_SERVICE_NAME_LEN covers the longest domain and suffix.
        write!(s, "{}/{}", self.0, kind.suffix()).expect("service name fits");
        s
    }
}

impl core::str::FromStr for Domain {
    type Err = DomainError;

    fn from_str(s: &str) -> Result<Self, DomainError> {
        Self::new(s)
    }
}

impl fmt::Display for Domain {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_live_under_the_domain() {
        let d = Domain::new("run-7").unwrap();
        assert_eq!(
            d.service_name(ServiceKind::Encoder).as_str(),
            "run-7/plant/encoder"
        );
        assert_eq!(
            Domain::default()
                .service_name(ServiceKind::Command)
                .as_str(),
            "motion/controller/command"
        );
        let long = [b'a'; MAX_DOMAIN_LEN];
        let long = core::str::from_utf8(&long).unwrap();
        for k in ServiceKind::ALL {
            assert!(Domain::new(long).unwrap().service_name(k).len() <= MAX_SERVICE_NAME_LEN);
        }
    }

    #[test]
    fn bad_domains_are_named() {
        assert_eq!(Domain::new(""), Err(DomainError::Empty));
        assert_eq!(Domain::new("a/b"), Err(DomainError::BadCharacter('/')));
        let long = [b'a'; MAX_DOMAIN_LEN + 1];
        assert_eq!(
            Domain::new(core::str::from_utf8(&long).unwrap()),
            Err(DomainError::TooLong)
        );
    }
}
