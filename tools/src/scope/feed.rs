//! The scope's link to a run: wait until a run lives in the domain, then
//! subscribe to `<domain>/controller/telemetry` from this process; let go
//! when the run has ended, and wait for the next one.
//!
//! While waiting the scope holds no iceoryx2 node, so `tools launch` (which
//! refuses a domain with live nodes and removes a dead run's files) is not
//! held up by a scope started first. The subscriber only reads: the
//! publisher lives on the controller's non-real-time telemetry thread and
//! overwrites the oldest sample when a subscriber lags (safe overflow), so a
//! slow or paused scope never blocks or slows the loop.

use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use shared_msgs::ipc::{self, Bus, Ipc, IpcError};
use shared_msgs::{Domain, Telemetry};

/// A run that sent nothing for this long has ended.
pub const IDLE: Duration = Duration::from_secs(2);

/// How often a waiting scope looks for a run.
const LOOK_EVERY: Duration = Duration::from_millis(200);

enum Link {
    Waiting {
        looked: Option<Instant>,
    },
    Attached {
        // Declared first: the port goes before its node.
        sub: Subscriber<Ipc, Telemetry, ()>,
        _bus: Bus,
        last: Instant,
    },
}

/// The subscription, attached or waiting.
pub struct Feed {
    domain: Domain,
    link: Link,
    /// Runs attached to so far.
    pub attachments: u64,
    /// The last set-up error while attaching (retried).
    pub last_error: Option<String>,
}

impl std::fmt::Debug for Feed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Feed")
            .field("domain", &self.domain)
            .field("attached", &self.attached())
            .finish()
    }
}

impl Feed {
    /// Waiting on `domain`.
    pub fn new(domain: Domain) -> Self {
        Self {
            domain,
            link: Link::Waiting { looked: None },
            attachments: 0,
            last_error: None,
        }
    }

    /// The domain.
    pub fn domain(&self) -> &Domain {
        &self.domain
    }

    /// Subscribed to a run now.
    pub fn attached(&self) -> bool {
        matches!(self.link, Link::Attached { .. })
    }

    fn attach(&self) -> Result<Option<Link>, IpcError> {
        if ipc::live_nodes(&self.domain)? == 0 {
            return Ok(None);
        }
        let bus = Bus::new(&self.domain, "tools-scope")?;
        let sub = bus.telemetry_subscriber()?;
        Ok(Some(Link::Attached {
            sub,
            _bus: bus,
            last: Instant::now(),
        }))
    }

    /// Take every sample that arrived (`on_sample` for each), attach or let
    /// go as runs start and end. Returns the number of samples taken.
    pub fn poll(&mut self, mut on_sample: impl FnMut(&Telemetry)) -> usize {
        match &mut self.link {
            Link::Waiting { looked } => {
                if looked.is_some_and(|t| t.elapsed() < LOOK_EVERY) {
                    return 0;
                }
                *looked = Some(Instant::now());
                match self.attach() {
                    Ok(Some(link)) => {
                        self.link = link;
                        self.attachments += 1;
                        self.last_error = None;
                    }
                    Ok(None) => {}
                    // A run starting up: its services may not be complete.
                    Err(e) => self.last_error = Some(e.to_string()),
                }
                0
            }
            Link::Attached { sub, last, .. } => {
                let mut n = 0;
                while let Ok(Some(s)) = sub.receive() {
                    on_sample(&s);
                    n += 1;
                }
                if n > 0 {
                    *last = Instant::now();
                } else if last.elapsed() > IDLE {
                    self.link = Link::Waiting { looked: None };
                }
                n
            }
        }
    }
}
