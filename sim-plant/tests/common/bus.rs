//! A fake controller on the bus: the tests of the real `sim-plant` binary
//! write commands, clock a lockstep plant and read its frames and truth
//! through `shared_msgs::ipc::Bus`, each run in its own domain, whose files
//! are removed at the end.

use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use shared_msgs::ipc::{Bus, CommandWriter, Ipc};
use shared_msgs::{ActuatorCommand, Domain, EncoderFrame, Header, PlantTruth, ServiceKind, Source};

/// Lockstep period of the fake controller, ns.
pub const PERIOD_NS: u64 = 1_000_000;

/// Limit of the test plant's one input, V.
pub const LIMIT: f64 = 1.0;

/// Encoder resolution of the test plant, m.
pub const RES: f64 = 1e-6;

/// A noise-free double integrator `y'' = u` with a 1 um encoder, a 1 kHz
/// real-time frame rate and a 20 ms watchdog, starting at `y = 0.5 um` with
/// velocity `v0` m/s (1e-3: one edge per ms). Written to a file of its own.
pub fn plant_file(tag: &str, v0: f64) -> PathBuf {
    let p = std::env::temp_dir().join(format!(
        "sim-plant-faults-{tag}-{}.toml",
        std::process::id()
    ));
    std::fs::write(
        &p,
        format!(
            r#"name = "fault-test"
[model]
a = [[0.0, 1.0], [0.0, 0.0]]
b = [[0.0], [1.0]]
c = [[1.0, 0.0]]
[[input]]
name = "u"
limit = {LIMIT:?}
[[output]]
name = "x"
resolution = {RES:?}
[sim]
frame-rate-hz = 1000.0
watchdog-ms = 20.0
initial-state = [5.0e-7, {v0:?}]
"#
        ),
    )
    .unwrap();
    p
}

/// The plant binary, run from the workspace root.
pub fn plant_cmd() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sim-plant"));
    c.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    c
}

struct Ports {
    // Ports first: they drop before the bus (declaration order).
    writer: CommandWriter,
    frames: Subscriber<Ipc, EncoderFrame, ()>,
    truth: Subscriber<Ipc, PlantTruth, ()>,
    wake: Notifier<Ipc>,
    _beat: Listener<Ipc>,
    _bus: Bus,
}

/// The test side of one run: its ports (created before the plant starts,
/// so the plant's publishers find the subscribers), the plant child, and
/// the lockstep clock. Dropping it kills a plant still running, closes the
/// ports and removes the domain's files.
pub struct FakeController {
    ports: Option<Ports>,
    child: Option<Child>,
    plant: PathBuf,
    /// The run's domain.
    pub domain: Domain,
    /// Sequence number of the last command written.
    pub seq: u64,
    /// Lockstep time the last command asked for, ns.
    pub t_ns: u64,
}

/// What one lockstep step brought.
#[derive(Debug)]
pub struct Step {
    /// Frames received during the step, in arrival order.
    pub frames: Vec<EncoderFrame>,
    /// The truth at the step's end.
    pub truth: PlantTruth,
}

impl FakeController {
    /// Start `sim-plant` on the test plant (`v0`, see [`plant_file`]) in
    /// `mode` with `--fault` for each of `faults`.
    pub fn start(tag: &str, mode: &str, v0: f64, faults: &[&str]) -> Self {
        let domain = Domain::new(&format!("spf-{tag}-{}", std::process::id())).unwrap();
        let _ = shared_msgs::ipc::remove_domain_files(&domain);
        let bus = Bus::new(&domain, "fake-controller").unwrap();
        let writer = bus.command_writer().unwrap();
        let frames = bus.encoder_subscriber().unwrap();
        let truth = bus.truth_subscriber().unwrap();
        let wake = bus.notifier(ServiceKind::CommandReady).unwrap();
        let beat = bus.listener(ServiceKind::Heartbeat).unwrap();
        let plant = plant_file(tag, v0);
        let mut cmd = plant_cmd();
        cmd.args([
            "--plant",
            plant.to_str().unwrap(),
            "--mode",
            mode,
            "--domain",
            domain.as_str(),
            "--no-rt",
        ]);
        for f in faults {
            cmd.args(["--fault", f]);
        }
        let child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        Self {
            ports: Some(Ports {
                writer,
                frames,
                truth,
                wake,
                _beat: beat,
                _bus: bus,
            }),
            child: Some(child),
            plant,
            domain,
            seq: 0,
            t_ns: 0,
        }
    }

    /// Write one command for the next period (`voltage` on the one input,
    /// `flags`), and wait until the plant has answered it (its truth at the
    /// new time arrived: frames may be dropped or held back on purpose, the
    /// truth never is). `None` if the plant exited instead.
    ///
    /// # Panics
    /// If the plant neither answers nor exits within 20 s.
    pub fn step(&mut self, voltage: f64, flags: u32) -> Option<Step> {
        self.seq += 1;
        self.t_ns += PERIOD_NS;
        let mut c = ActuatorCommand {
            header: Header::new(Source::Controller, 7, self.seq, self.t_ns - PERIOD_NS),
            tick: self.seq,
            frame_seq: u64::MAX,
            next_t_ns: self.t_ns,
            n_axes: 1,
            flags,
            voltage: [0.0; shared_msgs::MAX_AXES],
        };
        c.voltage[0] = voltage;
        self.p().writer.write(&c);
        let _ = self.p().wake.notify();
        let start = Instant::now();
        let mut frames = Vec::new();
        let mut last_kick = Instant::now();
        loop {
            while let Ok(Some(f)) = self.p().frames.receive() {
                frames.push(*f);
            }
            let mut done = None;
            while let Ok(Some(t)) = self.p().truth.receive() {
                if t.header.t_ns >= self.t_ns {
                    done = Some(*t);
                }
            }
            if let Some(truth) = done {
                // The frame went out before the truth, but iceoryx2 does not
                // order delivery across two services: wait a little for the
                // frame latched at the truth's time (not for ever: a test
                // may drop it on purpose).
                let grace = Instant::now();
                loop {
                    while let Ok(Some(f)) = self.p().frames.receive() {
                        frames.push(*f);
                    }
                    let latched = frames.iter().any(|f| f.header.t_ns >= truth.header.t_ns);
                    if latched || grace.elapsed() > Duration::from_millis(20) {
                        return Some(Step { frames, truth });
                    }
                    std::thread::sleep(Duration::from_micros(50));
                }
            }
            if let Some(Ok(Some(_))) = self.child.as_mut().map(|c| c.try_wait()) {
                return None;
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "the plant did not answer command {}",
                self.seq
            );
            if last_kick.elapsed() > Duration::from_millis(20) {
                let _ = self.p().wake.notify();
                last_kick = Instant::now();
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// `n` steps of the same command; all frames and truths.
    pub fn steps(
        &mut self,
        n: usize,
        voltage: f64,
        flags: u32,
    ) -> (Vec<EncoderFrame>, Vec<PlantTruth>) {
        let (mut frames, mut truths) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let s = self.step(voltage, flags).expect("the plant exited");
            frames.extend(s.frames);
            truths.push(s.truth);
        }
        (frames, truths)
    }

    /// Frames received so far (real time: poll often, the buffer is 256
    /// frames deep).
    pub fn receive_frames(&self, out: &mut Vec<(Instant, EncoderFrame)>) {
        while let Ok(Some(f)) = self.p().frames.receive() {
            out.push((Instant::now(), *f));
        }
    }

    /// Truths received so far.
    pub fn receive_truths(&self, out: &mut Vec<PlantTruth>) {
        while let Ok(Some(t)) = self.p().truth.receive() {
            out.push(*t);
        }
    }

    /// The newest truth, if one came.
    pub fn latest_truth(&self) -> Option<PlantTruth> {
        let mut last = None;
        while let Ok(Some(t)) = self.p().truth.receive() {
            last = Some(*t);
        }
        last
    }

    /// Latch a command without waiting (real time).
    pub fn write(&mut self, voltage: f64, flags: u32) {
        self.seq += 1;
        let mut c = ActuatorCommand {
            header: Header::new(Source::Controller, 7, self.seq, 0),
            tick: self.seq,
            frame_seq: u64::MAX,
            next_t_ns: 0,
            n_axes: 1,
            flags,
            voltage: [0.0; shared_msgs::MAX_AXES],
        };
        c.voltage[0] = voltage;
        self.p().writer.write(&c);
    }

    /// Wait for the plant to exit on its own (at most 20 s).
    pub fn wait_exit(mut self) -> Output {
        let child = self.child.take().unwrap();
        let start = Instant::now();
        let mut child = child;
        while child.try_wait().unwrap().is_none() {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "the plant did not exit"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        let out = child.wait_with_output().unwrap();
        self.finish();
        out
    }

    /// SIGTERM the plant and collect its output.
    pub fn stop(mut self) -> Output {
        let child = self.child.take().unwrap();
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        let out = child.wait_with_output().unwrap();
        self.finish();
        out
    }

    fn p(&self) -> &Ports {
        self.ports.as_ref().expect("ports open")
    }

    fn finish(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        if self.ports.take().is_some() {
            let _ = shared_msgs::ipc::remove_domain_files(&self.domain);
        }
        let _ = std::fs::remove_file(&self.plant);
    }
}

impl Drop for FakeController {
    fn drop(&mut self) {
        self.finish();
    }
}
