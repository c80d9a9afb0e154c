//! iceoryx2 set-up shared by every process on the bus: the controller, the
//! sim-plant, a hardware bridge, the tools.
//!
//! # Domains and users
//!
//! A [`Bus`] belongs to one [`Domain`] of one user. Its services are named
//! `<domain>/...` ([`ServiceKind::suffix`]) and every file iceoryx2 creates
//! for it starts with [`file_prefix`] = `iox2_<uid>_<domain>.`: shared memory
//! in `/dev/shm`, node and service files under the user's own root
//! [`root_dir`] = `/tmp/iceoryx2-<uid>` (0700, checked by [`ensure_root`] to
//! be ours and writable by nobody else). The dot cannot occur in a domain
//! and a uid is digits only, so no domain's prefix is a prefix of another
//! domain's or another user's, and [`remove_domain_files`] removes exactly
//! one domain's files of this user. Two runs with different domains, or of
//! different users, never see each other.
//!
//! `/dev/shm` is writable by everyone, so another user can still put a file
//! under our prefix there: [`prepare`] (run by [`Bus::new`]) refuses the
//! domain with the file, its owner and the fix. iceoryx2 makes the node
//! counter (`...global_mgmt`) 0666; [`Bus::new`] takes the group and other
//! bits off every file of its domain, so no other user can corrupt it.
//!
//! A run holds its domain's [`DomainLock`] (`flock` on
//! `<root>/<domain>.lock`) for its whole length: of two launches at once in
//! one domain exactly one starts.
//!
//! # Transport and the real-time path
//!
//! Measured with iceoryx2 0.10 on this machine (with
//! `controller::alloc_count`): `Publisher::loan_uninit`, `loan` and
//! `send_copy` allocate a 48-byte handle per sample, and
//! `WaitSet::wait_and_process_once` allocates on every wake-up; but
//! `Subscriber::receive`, `Notifier::notify`, the listener's
//! `try_wait`/`timed_wait`/`blocking_wait`, and the blackboard entry handles'
//! `update_with_copy` / `get` allocate nothing. The services are laid out so
//! the controller's real-time thread uses only the latter:
//!
//! | service | pattern | direction | real-time side uses |
//! |---|---|---|---|
//! | `plant/encoder` | publish-subscribe, [`ENCODER_BUFFER`] deep, safe overflow | plant -> controller | `receive()` only |
//! | `controller/command` | blackboard: a latched [`ActuatorCommand`] register, one slot per controller generation ([`COMMAND_SLOTS`]) | controller -> plant | `update_with_copy()` |
//! | `controller/wake` | event | controller -> plant | `notify()` (lockstep: "command ready") |
//! | `plant/heartbeat` | event | plant -> controller | `timed_wait()` (lockstep: "frame ready") |
//! | `controller/telemetry` | publish-subscribe | controller's non-real-time thread -> tools | (not on the RT thread) |
//! | `plant/truth` | publish-subscribe | sim-plant -> tools, tests | (not on the RT thread) |
//! | `controller/arm` | event | tools -> controller | `try_wait()` (`tools arm`) |
//! | `controller/dump` | publish-subscribe, [`DumpRequest`] | tools -> controller's flight writer thread | (not on the RT thread; `tools dump`) |
//!
//! Frames are a stream (each carries the edges since the previous one), so
//! they go over publish-subscribe with a deep buffer; a lost frame shows as a
//! sequence gap and as a jump of [`crate::AxisFrame::edge_total`]. Commands
//! are state (the newest one supersedes every older one), so a latched
//! register is the right model and its write is allocation-free; the plant
//! sees a new command by its sequence number, and in lockstep
//! `ActuatorCommand::next_t_ns` tells it how far to advance.
//!
//! # Ports are per thread
//!
//! `iceoryx2::service::ipc::Service` ports are not `Send`: a thread that
//! needs ports builds its own [`Bus`] (one node per thread). The thread-safe
//! service flavour would put a mutex on every call, which the real-time path
//! must not take.
//!
//! # Clean-up
//!
//! [`Bus::new`] removes the resources of dead nodes of its domain (a process
//! that crashed); [`remove_domain_files`] deletes every file of a domain once
//! no process of that run is left (tests and `tools launch` call it after
//! their children exited).

use std::format;
use std::string::{String, ToString};
use std::time::{Duration, Instant};
use std::vec::Vec;

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, NodeState, NodeView};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::writer::{EntryHandleMut, Writer};
use iceoryx2::prelude::{
    CallbackProgression, FileName, LogLevel, NodeName, Path, SemanticString, ServiceName,
    SignalHandlingMode, ZeroCopySend,
};
use iceoryx2::service::builder::blackboard::{BlackboardCreateError, BlackboardOpenError};
use iceoryx2::service::port_factory::blackboard::PortFactory as BlackboardFactory;

use crate::msgs::{ActuatorCommand, DumpRequest, EncoderFrame, PlantTruth, Telemetry};
use crate::names::{Domain, ServiceKind};

/// The iceoryx2 service flavour of the bus: inter-process, single-threaded
/// ports (no internal mutex).
pub type Ipc = iceoryx2::service::ipc::Service;

/// Blackboard keys of the latched [`ActuatorCommand`]: one slot per
/// controller generation. iceoryx2 0.10 does not release a writer's entry
/// handle when its process dies (dead-node clean-up removes the writer port
/// but the entry stays "held"), so a controller restarted after a SIGKILL
/// against a live plant could never write key 0 again. A new controller
/// takes the first free slot; a reader follows the slot written last.
pub const COMMAND_SLOTS: u64 = 8;

/// Frames the encoder subscriber buffers: 25.6 ms at the default 10 kHz frame
/// rate, so a controller pre-empted for a few host milliseconds loses none.
pub const ENCODER_BUFFER: usize = 256;

/// Telemetry and truth samples a subscriber buffers: a tool polling every
/// few milliseconds keeps up with a lockstep run several times faster than
/// real time.
pub const RECORD_BUFFER: usize = 4096;

/// Dump requests a subscriber buffers.
pub const DUMP_BUFFER: usize = 4;

/// Processes (nodes) one service admits: plant, controller (two nodes:
/// real-time and telemetry thread), tools, spare for monitors and bridges.
pub const MAX_NODES: usize = 12;

/// Subscribers (or listeners, readers) one service admits.
pub const MAX_SUBSCRIBERS: usize = 4;

/// Publishers (or notifiers) one service admits.
pub const MAX_PUBLISHERS: usize = 2;

/// Publishers the encoder service admits: one plant or bridge. A second
/// publisher joining would make the controller's subscriber connect to it
/// inside `receive`, on the real-time thread (67 allocations, measured), and
/// two sources of frames in one domain are a mistake anyway: the second is
/// refused at its creation, with an error that says so.
pub const MAX_FRAME_PUBLISHERS: usize = 1;

/// Event ids the bus uses: only the default one.
const EVENT_ID_MAX: usize = 16;

/// How long [`Bus::command_reader`] and [`Bus::command_writer`] retry while
/// the other side is creating the blackboard.
const BLACKBOARD_OPEN_TIMEOUT: Duration = Duration::from_secs(2);

/// Something in the iceoryx2 set-up failed. Set-up code only; the hot path
/// never builds one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IpcError {
    /// The node of this process could not be created.
    #[error("cannot create the iceoryx2 node {node:?} in domain {domain:?}: {reason}")]
    Node {
        /// Node name.
        node: String,
        /// Domain.
        domain: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// A service could not be opened or created, or a port on it could not
    /// be made.
    #[error("iceoryx2 service {service:?}: cannot {what}: {reason}")]
    Service {
        /// Full service name.
        service: String,
        /// What was attempted (e.g. "open or create", "create a subscriber").
        what: &'static str,
        /// What iceoryx2 said, and a hint where one helps.
        reason: String,
    },
    /// A file or directory of this user's domains is another user's, or
    /// others may write it.
    #[error("{path} {what}: {fix}")]
    Foreign {
        /// The file or directory.
        path: String,
        /// What is wrong with it.
        what: String,
        /// How to fix it.
        fix: String,
    },
    /// Another run holds the domain's lock ([`DomainLock`]).
    #[error("domain {domain:?} is in use by {holder}; use another --domain")]
    InUse {
        /// Domain.
        domain: String,
        /// Who holds it, as it wrote into the lock file.
        holder: String,
    },
    /// The domain does not make a valid iceoryx2 file prefix or service name.
    #[error("domain {domain:?} is not usable by iceoryx2: {reason}")]
    Domain {
        /// Domain.
        domain: String,
        /// Why.
        reason: String,
    },
}

/// The effective user id of this process: the owner of its domains.
pub fn uid() -> u32 {
    // SAFETY: geteuid(2) cannot fail and touches no memory.
    unsafe { libc::geteuid() }
}

/// iceoryx2's root directory for this user: `/tmp/iceoryx2-<uid>`, created
/// 0700 by [`prepare`]. Node and service files of every domain of this user
/// live under it, where no other user can write.
pub fn root_dir() -> std::path::PathBuf {
    std::path::PathBuf::from(format!("/tmp/iceoryx2-{}", uid()))
}

/// The prefix of every file of `domain` of this user: `iox2_<uid>_<domain>.`.
/// A uid is digits only, so the first `_` ends it; a domain has no dot, so
/// no prefix is a prefix of another user's or another domain's.
pub fn file_prefix(domain: &Domain) -> String {
    format!("iox2_{}_{}.", uid(), domain.as_str())
}

/// The iceoryx2 configuration of `domain`: the defaults with this user's
/// root directory ([`root_dir`]) and a per-user, per-domain file prefix.
/// Pure: [`prepare`] checks the directory and the files.
pub fn config_for(domain: &Domain) -> Result<Config, IpcError> {
    let bad = |what: &str, e: &dyn core::fmt::Debug| IpcError::Domain {
        domain: domain.to_string(),
        reason: format!("{what}: {e:?}"),
    };
    let mut config = Config::default();
    let prefix = file_prefix(domain);
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| bad("file prefix", &e))?;
    let root = root_dir();
    let root = Path::new(root.to_string_lossy().as_bytes()).map_err(|e| bad("root path", &e))?;
    config.global.set_root_path(&root);
    Ok(config)
}

/// Where shared memory lives.
const SHM_DIR: &str = "/dev/shm";

/// A file or directory that would let another user deny or spy on this
/// user's runs, with the command that fixes it.
fn foreign(path: &std::path::Path, what: String, fix: String) -> IpcError {
    IpcError::Foreign {
        path: path.display().to_string(),
        what,
        fix,
    }
}

/// Check this user's root directory ([`root_dir`]), creating it 0700 if
/// missing: it must be a directory (no symlink), owned by us, writable by
/// nobody else.
pub fn ensure_root() -> Result<std::path::PathBuf, IpcError> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt};
    let root = root_dir();
    let me = uid();
    match std::fs::DirBuilder::new().mode(0o700).create(&root) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => {
            return Err(foreign(
                &root,
                format!("cannot be created: {e}"),
                "check that /tmp is writable".into(),
            ));
        }
    }
    let rm = format!(
        "remove it (`rm -rf {}`) as its owner or root",
        root.display()
    );
    let m = std::fs::symlink_metadata(&root)
        .map_err(|e| foreign(&root, format!("cannot be read: {e}"), rm.clone()))?;
    if !m.file_type().is_dir() {
        return Err(foreign(&root, "is not a directory".into(), rm));
    }
    if m.uid() != me {
        return Err(foreign(
            &root,
            format!("is owned by uid {}, not you (uid {me})", m.uid()),
            rm,
        ));
    }
    if m.mode() & 0o022 != 0 {
        return Err(foreign(
            &root,
            format!(
                "has mode {:o}: other users can write in it",
                m.mode() & 0o7777
            ),
            format!("`chmod 700 {}`", root.display()),
        ));
    }
    Ok(root)
}

/// Check `domain` before a node of it is made: this user's root directory
/// ([`ensure_root`]) and no file in `/dev/shm` with the domain's prefix that
/// another user owns (one pre-created there would make every node of the
/// domain fail, e.g. with `UnableToGenerateUniqueNodeId`).
pub fn prepare(domain: &Domain) -> Result<(), IpcError> {
    use std::os::unix::fs::MetadataExt;
    ensure_root()?;
    let me = uid();
    for p in shm_files(domain) {
        let Ok(m) = std::fs::symlink_metadata(&p) else {
            continue; // removed meanwhile
        };
        if m.uid() != me {
            return Err(foreign(
                &p,
                format!("is owned by uid {}, not you (uid {me})", m.uid()),
                format!("remove it (`rm {}`) or use another --domain", p.display()),
            ));
        }
        if !m.file_type().is_file() {
            return Err(foreign(
                &p,
                "is not a plain file".into(),
                format!("remove it (`rm {}`) or use another --domain", p.display()),
            ));
        }
    }
    Ok(())
}

/// iceoryx2 makes a few files of a domain writable by everyone (the node
/// counter `...global_mgmt` is 0666): take the group and other bits off
/// every file of `domain` this user owns, so no other user can corrupt it.
/// The processes of a run are all this user's, and open them as the owner.
fn restrict_modes(domain: &Domain) {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let me = uid();
    for p in shm_files(domain) {
        if let Ok(m) = std::fs::symlink_metadata(&p)
            && m.file_type().is_file()
            && m.uid() == me
            && m.mode() & 0o077 != 0
        {
            let _ = std::fs::set_permissions(&p, std::fs::Permissions::from_mode(m.mode() & 0o700));
        }
    }
}

/// Files in `/dev/shm` with `domain`'s prefix, whoever owns them.
fn shm_files(domain: &Domain) -> Vec<std::path::PathBuf> {
    let prefix = file_prefix(domain);
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_str()
                .is_some_and(|n| n.starts_with(&prefix))
        })
        .map(|e| e.path())
        .collect()
}

/// The lock file of `domain`: `<root>/<domain>.lock` ([`root_dir`]). Its
/// name has no [`file_prefix`], so [`remove_domain_files`] never touches it.
pub fn lock_path(domain: &Domain) -> std::path::PathBuf {
    root_dir().join(format!("{}.lock", domain.as_str()))
}

/// An exclusive `flock` on [`lock_path`], held for a whole run of the
/// domain (`tools launch`). Dropping it removes the file, then unlocks.
#[derive(Debug)]
pub struct DomainLock {
    file: std::fs::File,
    path: std::path::PathBuf,
}

impl DomainLock {
    /// Take the lock of `domain` for `holder` (e.g. "tools launch pid 42",
    /// written into the file for whoever is refused), or fail at once with
    /// [`IpcError::InUse`]. Atomic: of two processes at once exactly one
    /// gets it.
    pub fn acquire(domain: &Domain, holder: &str) -> Result<Self, IpcError> {
        use std::io::{Read, Seek, Write};
        use std::os::fd::AsRawFd;
        use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
        ensure_root()?;
        let path = lock_path(domain);
        let io = |what: &str, e: std::io::Error| {
            foreign(
                &path,
                format!("cannot {what}: {e}"),
                "check the directory".into(),
            )
        };
        loop {
            let mut file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .mode(0o600)
                .custom_flags(libc::O_NOFOLLOW)
                .open(&path)
                .map_err(|e| io("open", e))?;
            // SAFETY: flock(2) on a descriptor we own.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
                let e = std::io::Error::last_os_error();
                if e.raw_os_error() != Some(libc::EWOULDBLOCK) {
                    return Err(io("lock", e));
                }
                // The holder writes its name just after it locks: give it
                // a moment to, so the refusal can name it.
                let mut who = String::new();
                for _ in 0..20 {
                    who.clear();
                    let _ = file.rewind();
                    let _ = file.read_to_string(&mut who);
                    if !who.trim().is_empty() {
                        break;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(5));
                }
                let who = who.trim();
                return Err(IpcError::InUse {
                    domain: domain.to_string(),
                    holder: if who.is_empty() {
                        "another process".into()
                    } else {
                        who.to_string()
                    },
                });
            }
            // The holder before us may have removed the file between our
            // open and our lock: then we hold a lock nobody sees; retry.
            let ours = file.metadata().map_err(|e| io("stat", e))?;
            match std::fs::symlink_metadata(&path) {
                Ok(now) if now.ino() == ours.ino() && now.dev() == ours.dev() => {}
                _ => continue,
            }
            file.set_len(0).map_err(|e| io("write", e))?;
            file.rewind().map_err(|e| io("write", e))?;
            file.write_all(holder.as_bytes())
                .map_err(|e| io("write", e))?;
            return Ok(Self { file, path });
        }
    }

    /// The lock file.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }
}

impl Drop for DomainLock {
    fn drop(&mut self) {
        // Removed while still locked (see `acquire`'s inode check); the
        // lock goes with the descriptor.
        let _ = std::fs::remove_file(&self.path);
        let _ = &self.file;
    }
}

/// Make iceoryx2 log only errors (its warnings during a normal open-or-create
/// race are noise for users) unless `IOX2_LOG_LEVEL` says otherwise.
pub fn quiet_logs() {
    iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Error);
}

/// One process's (or one thread's) node on the bus of a domain.
#[derive(Debug)]
pub struct Bus {
    domain: Domain,
    node: Node<Ipc>,
}

/// Publishers the publish-subscribe service `kind` admits.
fn max_publishers(kind: ServiceKind) -> usize {
    match kind {
        ServiceKind::Encoder => MAX_FRAME_PUBLISHERS,
        _ => MAX_PUBLISHERS,
    }
}

fn service_err(service: &ServiceName, what: &'static str, e: impl core::fmt::Debug) -> IpcError {
    IpcError::Service {
        service: service.as_str().to_string(),
        what,
        reason: format!("{e:?}"),
    }
}

impl Bus {
    /// Create a node named `node_name` in `domain`. Signal handling stays
    /// with the caller (iceoryx2's own handler is disabled). Resources of
    /// dead nodes of this domain are cleaned up on the way.
    pub fn new(domain: &Domain, node_name: &str) -> Result<Self, IpcError> {
        let config = config_for(domain)?;
        prepare(domain)?;
        let name = NodeName::new(node_name).map_err(|e| IpcError::Node {
            node: node_name.to_string(),
            domain: domain.to_string(),
            reason: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| IpcError::Node {
                node: node_name.to_string(),
                domain: domain.to_string(),
                reason: format!(
                    "{e:?} (a file of the domain may be damaged: once no process of the \
                     domain runs, `rm {SHM_DIR}/{}*`, or use another --domain)",
                    file_prefix(domain)
                ),
            })?;
        restrict_modes(domain);
        Ok(Self {
            domain: domain.clone(),
            node,
        })
    }

    /// The domain.
    pub fn domain(&self) -> &Domain {
        &self.domain
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// The iceoryx2 name of `kind`'s service in this domain.
    pub fn service_name(&self, kind: ServiceKind) -> Result<ServiceName, IpcError> {
        let name = self.domain.service_name(kind);
        ServiceName::new(name.as_str()).map_err(|e| IpcError::Domain {
            domain: self.domain.to_string(),
            reason: format!("service name {name:?}: {e:?}"),
        })
    }

    fn pubsub<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
        &self,
        kind: ServiceKind,
        buffer: usize,
    ) -> Result<
        (
            ServiceName,
            iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
        ),
        IpcError,
    > {
        let name = self.service_name(kind)?;
        let factory = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .max_publishers(max_publishers(kind))
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .subscriber_max_buffer_size(buffer)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| {
                service_err(
                    &name,
                    "open or create",
                    format!(
                        "{e:?} (a process of another protocol version or build may hold the \
                         service; stop it or use another --domain)"
                    ),
                )
            })?;
        Ok((name, factory))
    }

    fn publisher<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
        &self,
        kind: ServiceKind,
        buffer: usize,
    ) -> Result<Publisher<Ipc, T, ()>, IpcError> {
        let (name, factory) = self.pubsub::<T>(kind, buffer)?;
        let create = || factory.publisher_builder().max_loaned_samples(2).create();
        let full = |e: &PublisherCreateError| {
            matches!(e, PublisherCreateError::ExceedsMaxSupportedPublishers)
        };
        match create() {
            // The slot may still be held by a publisher whose process died:
            // clean up after dead nodes once and try again.
            Err(e) if full(&e) => {
                let _ = cleanup_dead_nodes(&self.domain);
                create()
            }
            r => r,
        }
        .map_err(|e| {
            if full(&e) {
                IpcError::Service {
                    service: name.as_str().to_string(),
                    what: "create a publisher",
                    reason: format!(
                        "the service admits {} publisher(s) and a live process holds it: \
                         another plant or bridge runs in domain {:?} (stop it or use \
                         another --domain)",
                        max_publishers(kind),
                        self.domain.to_string()
                    ),
                }
            } else {
                service_err(&name, "create a publisher", e)
            }
        })
    }

    fn subscriber<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
        &self,
        kind: ServiceKind,
        buffer: usize,
    ) -> Result<Subscriber<Ipc, T, ()>, IpcError> {
        let (name, factory) = self.pubsub::<T>(kind, buffer)?;
        factory
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| service_err(&name, "create a subscriber", e))
    }

    /// Plant side of `plant/encoder`.
    pub fn encoder_publisher(&self) -> Result<Publisher<Ipc, EncoderFrame, ()>, IpcError> {
        self.publisher(ServiceKind::Encoder, ENCODER_BUFFER)
    }

    /// Controller side of `plant/encoder`.
    pub fn encoder_subscriber(&self) -> Result<Subscriber<Ipc, EncoderFrame, ()>, IpcError> {
        self.subscriber(ServiceKind::Encoder, ENCODER_BUFFER)
    }

    /// Controller (telemetry thread) side of `controller/telemetry`.
    pub fn telemetry_publisher(&self) -> Result<Publisher<Ipc, Telemetry, ()>, IpcError> {
        self.publisher(ServiceKind::Telemetry, RECORD_BUFFER)
    }

    /// Tools side of `controller/telemetry`.
    pub fn telemetry_subscriber(&self) -> Result<Subscriber<Ipc, Telemetry, ()>, IpcError> {
        self.subscriber(ServiceKind::Telemetry, RECORD_BUFFER)
    }

    /// Sim-plant side of `plant/truth`.
    pub fn truth_publisher(&self) -> Result<Publisher<Ipc, PlantTruth, ()>, IpcError> {
        self.publisher(ServiceKind::Truth, RECORD_BUFFER)
    }

    /// Tools side of `plant/truth`.
    pub fn truth_subscriber(&self) -> Result<Subscriber<Ipc, PlantTruth, ()>, IpcError> {
        self.subscriber(ServiceKind::Truth, RECORD_BUFFER)
    }

    /// Tools side of `controller/dump` (`tools dump`).
    pub fn dump_publisher(&self) -> Result<Publisher<Ipc, DumpRequest, ()>, IpcError> {
        self.publisher(ServiceKind::Dump, DUMP_BUFFER)
    }

    /// Controller side of `controller/dump` (its flight writer thread, not
    /// the real-time one).
    pub fn dump_subscriber(&self) -> Result<Subscriber<Ipc, DumpRequest, ()>, IpcError> {
        self.subscriber(ServiceKind::Dump, DUMP_BUFFER)
    }

    fn event(
        &self,
        kind: ServiceKind,
    ) -> Result<
        (
            ServiceName,
            iceoryx2::service::port_factory::event::PortFactory<Ipc>,
        ),
        IpcError,
    > {
        let name = self.service_name(kind)?;
        let factory = self
            .node
            .service_builder(&name)
            .event()
            .max_notifiers(MAX_SUBSCRIBERS)
            .max_listeners(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .event_id_max_value(EVENT_ID_MAX)
            .open_or_create()
            .map_err(|e| service_err(&name, "open or create", e))?;
        Ok((name, factory))
    }

    /// A notifier on the event service `kind` ([`ServiceKind::Heartbeat`] or
    /// [`ServiceKind::CommandReady`]).
    pub fn notifier(&self, kind: ServiceKind) -> Result<Notifier<Ipc>, IpcError> {
        let (name, factory) = self.event(kind)?;
        factory
            .notifier_builder()
            .create()
            .map_err(|e| service_err(&name, "create a notifier", e))
    }

    /// A listener on the event service `kind`.
    pub fn listener(&self, kind: ServiceKind) -> Result<Listener<Ipc>, IpcError> {
        let (name, factory) = self.event(kind)?;
        factory
            .listener_builder()
            .create()
            .map_err(|e| service_err(&name, "create a listener", e))
    }

    /// Open the command blackboard, or create it (holding a never-written
    /// [`ActuatorCommand::default()`], protocol version 0) if nobody has.
    /// Either side may come first.
    fn command_board(&self) -> Result<(ServiceName, BlackboardFactory<Ipc, u64>), IpcError> {
        let name = self.service_name(ServiceKind::Command)?;
        let start = Instant::now();
        loop {
            let opened = self
                .node
                .service_builder(&name)
                .blackboard_opener::<u64>()
                .max_readers(MAX_SUBSCRIBERS)
                .max_nodes(MAX_NODES)
                .open();
            let retry = match opened {
                Ok(f) => return Ok((name, f)),
                Err(
                    BlackboardOpenError::DoesNotExist | BlackboardOpenError::IsMarkedForDestruction,
                ) => {
                    match self
                        .node
                        .service_builder(&name)
                        .blackboard_creator::<u64>()
                        .max_readers(MAX_SUBSCRIBERS)
                        .max_nodes(MAX_NODES)
                        .add::<ActuatorCommand>(0, ActuatorCommand::default())
                        .add::<ActuatorCommand>(1, ActuatorCommand::default())
                        .add::<ActuatorCommand>(2, ActuatorCommand::default())
                        .add::<ActuatorCommand>(3, ActuatorCommand::default())
                        .add::<ActuatorCommand>(4, ActuatorCommand::default())
                        .add::<ActuatorCommand>(5, ActuatorCommand::default())
                        .add::<ActuatorCommand>(6, ActuatorCommand::default())
                        .add::<ActuatorCommand>(7, ActuatorCommand::default())
                        .create()
                    {
                        Ok(f) => return Ok((name, f)),
                        Err(
                            e @ (BlackboardCreateError::AlreadyExists
                            | BlackboardCreateError::IsBeingCreatedByAnotherInstance
                            | BlackboardCreateError::HangsInCreation),
                        ) => format!("{e:?}"),
                        Err(e) => return Err(service_err(&name, "create the blackboard", e)),
                    }
                }
                Err(e @ BlackboardOpenError::HangsInCreation) => format!("{e:?}"),
                Err(e) => {
                    return Err(service_err(
                        &name,
                        "open the blackboard",
                        format!("{e:?} (another build or protocol version may hold it)"),
                    ));
                }
            };
            if start.elapsed() > BLACKBOARD_OPEN_TIMEOUT {
                return Err(service_err(&name, "open or create the blackboard", retry));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Controller side of `controller/command`: the one writer of the
    /// latched command.
    pub fn command_writer(&self) -> Result<CommandWriter, IpcError> {
        let (name, factory) = self.command_board()?;
        let writer = factory.writer_builder().create().map_err(|e| {
            service_err(
                &name,
                "create the writer (is another controller running in this domain?)",
                e,
            )
        })?;
        // The first slot no (dead) writer holds.
        for key in 0..COMMAND_SLOTS {
            match writer.entry::<ActuatorCommand>(&key) {
                Ok(entry) => {
                    return Ok(CommandWriter {
                        entry,
                        _writer: writer,
                        _factory: factory,
                    });
                }
                Err(iceoryx2::port::writer::EntryHandleMutError::HandleAlreadyExists) => continue,
                Err(e) => return Err(service_err(&name, "get the command entry", e)),
            }
        }
        Err(service_err(
            &name,
            "get a command slot",
            format!(
                "all {COMMAND_SLOTS} slots are held by controllers that died without clean-up; \
                 restart the plant (or bridge) of this domain, or use another --domain"
            ),
        ))
    }

    /// Plant (or bridge) side of `controller/command`.
    pub fn command_reader(&self) -> Result<CommandReader, IpcError> {
        let (name, factory) = self.command_board()?;
        let reader = factory
            .reader_builder()
            .create()
            .map_err(|e| service_err(&name, "create a reader", e))?;
        let entries = (0..COMMAND_SLOTS)
            .map(|key| {
                reader
                    .entry::<ActuatorCommand>(&key)
                    .map_err(|e| service_err(&name, "get the command entries", e))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(CommandReader {
            entries,
            seen: core::cell::Cell::new([(0, 0, 0); COMMAND_SLOTS as usize]),
            current: core::cell::Cell::new(0),
            _reader: reader,
            _factory: factory,
        })
    }
}

/// The controller's handle on the latched command. Fields drop in order:
/// entry, writer, service.
pub struct CommandWriter {
    entry: EntryHandleMut<Ipc, u64, ActuatorCommand>,
    _writer: Writer<Ipc, u64>,
    _factory: BlackboardFactory<Ipc, u64>,
}

impl core::fmt::Debug for CommandWriter {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("CommandWriter")
    }
}

impl CommandWriter {
    /// Latch `command`. Allocation-free and wait-free.
    #[inline]
    pub fn write(&self, command: &ActuatorCommand) {
        self.entry.update_with_copy(*command);
    }
}

/// The plant's handle on the latched command: it follows the slot that
/// changed last (see [`COMMAND_SLOTS`]).
pub struct CommandReader {
    entries: Vec<EntryHandle<Ipc, u64, ActuatorCommand>>,
    /// `(version, epoch, seq)` of every slot at the last read.
    seen: core::cell::Cell<[(u32, u64, u64); COMMAND_SLOTS as usize]>,
    current: core::cell::Cell<usize>,
    _reader: Reader<Ipc, u64>,
    _factory: BlackboardFactory<Ipc, u64>,
}

impl core::fmt::Debug for CommandReader {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("CommandReader")
    }
}

impl CommandReader {
    /// The newest command (a copy), from the slot written last.
    /// `header.version == 0` means no controller has written one yet.
    /// Allocation-free.
    #[inline]
    pub fn read(&self) -> ActuatorCommand {
        let mut seen = self.seen.get();
        let mut current = self.current.get();
        let mut newest = *self.entries[current].get();
        for (k, e) in self.entries.iter().enumerate() {
            let c = *e.get();
            let id = (c.header.version, c.header.epoch, c.header.seq);
            if id != seen[k] {
                seen[k] = id;
                if c.header.version != 0 {
                    current = k;
                    newest = c;
                }
            }
        }
        self.seen.set(seen);
        self.current.set(current);
        newest
    }
}

/// Call `f` with the state of every node (process or thread) of `domain`.
fn for_each_node(domain: &Domain, mut f: impl FnMut(NodeState<Ipc>)) -> Result<(), IpcError> {
    let config = config_for(domain)?;
    prepare(domain)?;
    Node::<Ipc>::list(&config, |state| {
        f(state);
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Node {
        node: "(listing)".into(),
        domain: domain.to_string(),
        reason: format!("{e:?}"),
    })
}

/// Remove the resources that dead processes of `domain` left behind
/// (iceoryx2's own dead-node clean-up). Returns how many nodes were cleaned.
pub fn cleanup_dead_nodes(domain: &Domain) -> Result<usize, IpcError> {
    let mut dead = Vec::new();
    for_each_node(domain, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
    })?;
    let n = dead.len();
    for view in dead {
        // A node another process is cleaning concurrently is not an error.
        let _ = view.try_remove_stale_resources();
    }
    Ok(n)
}

/// Processes (nodes) of `domain` alive now: a launcher refuses a domain in
/// use, since two runs in one domain would drive one plant from two
/// controllers.
pub fn live_nodes(domain: &Domain) -> Result<usize, IpcError> {
    Ok(live_node_names(domain)?.len())
}

/// Names of the processes (nodes) of `domain` alive now (`sim-plant`,
/// `controller`, a bridge's own name, ...): `tools launch --no-plant` joins
/// a running bridge but refuses a domain that already has a controller.
pub fn live_node_names(domain: &Domain) -> Result<Vec<String>, IpcError> {
    let mut names = Vec::new();
    for_each_node(domain, |state| {
        if let NodeState::Alive(view) = state {
            names.push(
                view.details()
                    .as_ref()
                    .map_or_else(String::new, |d| d.name().as_str().to_string()),
            );
        }
    })?;
    Ok(names)
}

/// Files of `domain` of this user that exist now: every file whose name
/// starts with [`file_prefix`] in `/dev/shm` (whoever owns it) and
/// (recursively) in this user's root directory ([`root_dir`]).
pub fn domain_files(domain: &Domain) -> Result<Vec<std::path::PathBuf>, IpcError> {
    let prefix = file_prefix(domain);
    let mut found = shm_files(domain);
    walk(&root_dir(), &mut |p| {
        if p.file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with(&prefix))
        {
            found.push(p.to_path_buf());
        }
    });
    Ok(found)
}

/// Delete every file of `domain` ([`domain_files`]) this user owns (a file
/// another user put in `/dev/shm` under our prefix stays, and [`prepare`]
/// reports it). Call it only when no process of that run is alive. Returns
/// the paths removed.
pub fn remove_domain_files(domain: &Domain) -> Result<Vec<std::path::PathBuf>, IpcError> {
    use std::os::unix::fs::MetadataExt;
    let me = uid();
    Ok(domain_files(domain)?
        .into_iter()
        .filter(|p| std::fs::symlink_metadata(p).is_ok_and(|m| m.uid() == me))
        .filter(|p| std::fs::remove_file(p).is_ok())
        .collect())
}

fn walk(dir: &std::path::Path, f: &mut dyn FnMut(&std::path::Path)) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        match e.file_type() {
            Ok(t) if t.is_dir() => walk(&p, f),
            Ok(_) => f(&p),
            Err(_) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{Header, Source};

    fn domain(tag: &str) -> Domain {
        Domain::new(&format!("ipc-test-{tag}-{}", std::process::id())).unwrap()
    }

    #[test]
    fn prefixes_of_different_domains_do_not_nest() {
        let a = Domain::new("a").unwrap();
        let ab = Domain::new("a_b").unwrap();
        assert!(!file_prefix(&ab).starts_with(&file_prefix(&a)));
        let me = uid();
        assert_eq!(
            config_for(&a).unwrap().global.prefix.as_str(),
            format!("iox2_{me}_a.")
        );
        assert_eq!(
            config_for(&a).unwrap().global.root_path().as_str(),
            format!("/tmp/iceoryx2-{me}")
        );
    }

    #[test]
    fn command_register_and_frames_cross_and_files_are_per_domain() {
        quiet_logs();
        let d = domain("bus");
        {
            let plant = Bus::new(&d, "plant").unwrap();
            let ctrl = Bus::new(&d, "controller").unwrap();
            let reader = plant.command_reader().unwrap();
            assert_eq!(reader.read().header.version, 0, "never written");
            let writer = ctrl.command_writer().unwrap();
            let mut c = ActuatorCommand {
                header: Header::new(Source::Controller, 1, 3, 1000),
                n_axes: 2,
                ..Default::default()
            };
            c.voltage[1] = 0.25;
            writer.write(&c);
            assert_eq!(reader.read(), c);

            let sub = ctrl.encoder_subscriber().unwrap();
            let publ = plant.encoder_publisher().unwrap();
            let f = EncoderFrame {
                header: Header::new(Source::SimPlant, 1, 7, 2000),
                ..Default::default()
            };
            // One source of frames per domain: a second plant is refused.
            let second = plant.encoder_publisher().map(|_| ()).unwrap_err();
            assert!(
                second.to_string().contains("another plant or bridge"),
                "{second}"
            );
            publ.send_copy(f).unwrap();
            let got = sub.receive().unwrap().expect("frame arrives");
            assert_eq!(got.header.seq, 7);
            assert!(sub.receive().unwrap().is_none());

            let listener = ctrl.listener(ServiceKind::Heartbeat).unwrap();
            let notifier = plant.notifier(ServiceKind::Heartbeat).unwrap();
            notifier.notify().unwrap();
            let n = listener
                .timed_wait(|_| {}, Duration::from_millis(500))
                .unwrap();
            assert_eq!(n, 1);

            // Another domain sees none of it.
            let other = domain("other");
            let other_bus = Bus::new(&other, "x").unwrap();
            let other_sub = other_bus.encoder_subscriber().unwrap();
            publ.send_copy(f).unwrap();
            assert!(other_sub.receive().unwrap().is_none());
            let files = domain_files(&d).unwrap();
            assert!(!files.is_empty(), "the run has files");
            assert!(
                files
                    .iter()
                    .all(|p| p.to_string_lossy().contains(&file_prefix(&d))),
                "{files:?}"
            );
            drop(other_sub);
            drop(other_bus);
            remove_domain_files(&other).unwrap();
        }
        remove_domain_files(&d).unwrap();
        assert!(domain_files(&d).unwrap().is_empty());
    }
}
