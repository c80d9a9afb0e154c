//! The real-time path allocates nothing: the iceoryx2 calls the loop relies
//! on, and the control core (estimator, governor, PID, validation) over many
//! ticks. Counted per thread by the counting global allocator.

use std::time::Duration;

use controller::alloc_count::{CountingAllocator, count_allocations};
use controller::config::ControllerConfig;
use controller::daemon::clock::Tick;
use controller::daemon::core::ControlCore;
use controller::daemon::flight;
use controller::factory::{self, BuildContext};
use controller::mpc::backend::Method;
use shared_msgs::ipc::{self, Bus};
use shared_msgs::plant::PlantDescription;
use shared_msgs::{
    ActuatorCommand, Domain, Edge, EncoderFrame, Header, ServiceKind, Source, Telemetry,
};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn the_iceoryx2_calls_of_the_loop_do_not_allocate() {
    ipc::quiet_logs();
    let d = Domain::new(&format!("alloc-{}", std::process::id())).unwrap();
    {
        let bus = Bus::new(&d, "test").unwrap();
        let sub = bus.encoder_subscriber().unwrap();
        let publ = bus.encoder_publisher().unwrap();
        let writer = bus.command_writer().unwrap();
        let reader = bus.command_reader().unwrap();
        let notifier = bus.notifier(ServiceKind::CommandReady).unwrap();
        let listener = bus.listener(ServiceKind::CommandReady).unwrap();
        // Connect everything once (connections are set up lazily).
        publ.send_copy(EncoderFrame::default()).unwrap();
        let _ = sub.receive().unwrap();
        notifier.notify().unwrap();
        let _ = listener.try_wait(|_| {});

        let mut cmd = ActuatorCommand::default();
        for k in 0..100u64 {
            // Frames arrive (publishing is the plant's side: not counted).
            let mut f = EncoderFrame::default();
            f.header.seq = k;
            publ.send_copy(f).unwrap();
            let (n, seen) = count_allocations(|| {
                let mut seen = 0;
                while let Ok(Some(s)) = sub.receive() {
                    seen += s.header.seq as usize + 1;
                }
                cmd.header.seq = k;
                writer.write(&cmd);
                let c = reader.read();
                notifier.notify().unwrap();
                let woke = listener
                    .timed_wait(|_| {}, Duration::from_millis(100))
                    .unwrap();
                let none = listener.try_wait(|_| {}).unwrap();
                // A wait that times out.
                let _ = listener
                    .timed_wait(|_| {}, Duration::from_micros(100))
                    .unwrap();
                assert_eq!((c.header.seq, woke, none), (k, 1, 0));
                seen
            });
            assert_eq!(n, 0, "iteration {k} allocated");
            assert_eq!(seen, k as usize + 1);
        }
    }
    ipc::remove_domain_files(&d).unwrap();
}

/// What the loop's thread does per tick on the bus (real time): receive
/// the frames, write the command, poll the re-arm listener.
struct LoopSide {
    sub: iceoryx2::port::subscriber::Subscriber<ipc::Ipc, EncoderFrame, ()>,
    writer: ipc::CommandWriter,
    arm: iceoryx2::port::listener::Listener<ipc::Ipc>,
    _bus: Bus,
}

impl LoopSide {
    fn tick(&self, k: u64) -> usize {
        let mut seen = 0;
        while let Ok(Some(_)) = self.sub.receive() {
            seen += 1;
        }
        let mut cmd = ActuatorCommand::default();
        cmd.header.seq = k;
        self.writer.write(&cmd);
        let _ = self.arm.try_wait(|_| {});
        seen
    }
}

#[test]
fn processes_joining_and_leaving_the_services_do_not_make_the_loop_allocate() {
    use std::sync::atomic::{AtomicU32, Ordering};
    ipc::quiet_logs();
    let d = Domain::new(&format!("join-{}", std::process::id())).unwrap();
    // 0: running, 1..: a newcomer has joined (see below), 99: stop.
    let phase = AtomicU32::new(0);
    std::thread::scope(|s| {
        // The plant: frames every 100 us.
        // In phase 6 it restarts: its publisher leaves and a new one joins.
        s.spawn(|| {
            let bus = Bus::new(&d, "plant").unwrap();
            let mut publ = bus.encoder_publisher().unwrap();
            let _reader = bus.command_reader().unwrap();
            let mut k = 0u64;
            let mut restarted = false;
            while phase.load(Ordering::Relaxed) != 99 {
                if phase.load(Ordering::Relaxed) == 6 && !restarted {
                    drop(publ);
                    std::thread::sleep(Duration::from_millis(30));
                    publ = bus.encoder_publisher().unwrap();
                    restarted = true;
                    std::thread::sleep(Duration::from_millis(30));
                    phase.store(7, Ordering::Relaxed);
                }
                let mut f = EncoderFrame::default();
                f.header.seq = k;
                let _ = publ.send_copy(f);
                k += 1;
                std::thread::sleep(Duration::from_micros(100));
            }
        });
        // Newcomers, one after the other: a subscriber of the frames (a
        // scope, a checker), a notifier on the re-arm service (`tools arm`),
        // a second command reader; each then leaves.
        s.spawn(|| {
            while phase.load(Ordering::Relaxed) == 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
            let bus = Bus::new(&d, "newcomer").unwrap();
            {
                let _sub = bus.encoder_subscriber().unwrap();
                phase.store(2, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(30));
            }
            // A second publisher of frames is refused at its creation (the
            // encoder service admits one): a publisher that joined would
            // make the loop's subscriber connect to it inside `receive`.
            {
                let second = bus.encoder_publisher();
                assert!(second.is_err(), "a second frame publisher was admitted");
                phase.store(3, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(30));
            }
            {
                let n = bus.notifier(ServiceKind::Arm).unwrap();
                let _ = n.notify();
                phase.store(4, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(30));
            }
            {
                let _r = bus.command_reader().unwrap();
                phase.store(5, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(30));
            }
            phase.store(6, Ordering::Relaxed);
        });
        let bus = Bus::new(&d, "controller").unwrap();
        let side = LoopSide {
            sub: bus.encoder_subscriber().unwrap(),
            writer: bus.command_writer().unwrap(),
            arm: bus.listener(ServiceKind::Arm).unwrap(),
            _bus: bus,
        };
        // Connected once before counting, as the daemon does at start.
        let t0 = std::time::Instant::now();
        while side.tick(0) == 0 && t0.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(1));
        }
        let mut by_phase = [0u64; 8];
        let mut frames = 0;
        phase.store(1, Ordering::Relaxed);
        let mut k = 1;
        loop {
            let p = phase.load(Ordering::Relaxed) as usize;
            let (n, seen) = count_allocations(|| side.tick(k));
            by_phase[p.min(7)] += n;
            frames += seen;
            k += 1;
            if p == 7 {
                break;
            }
            std::thread::sleep(Duration::from_micros(500));
        }
        phase.store(99, Ordering::Relaxed);
        eprintln!(
            "allocations by phase (running, subscriber, refused second publisher, arm \
             notifier, reader, -, plant restart): {by_phase:?}"
        );
        assert!(frames > 0);
        assert_eq!(
            by_phase[..6],
            [0; 6],
            "the loop thread allocated while others joined"
        );
        // A restarted plant is a new publisher: the subscriber connects to it
        // inside `receive` and allocates. The daemon is latched in a fault
        // by then (its frames stopped for longer than the frame timeout, and
        // the new plant's frames carry a new epoch), so this happens with
        // the output at zero; the figure is printed, not asserted.
        eprintln!(
            "plant restart: {} allocations on the loop thread",
            by_phase[6] + by_phase[7]
        );
    });
    ipc::remove_domain_files(&d).unwrap();
}

#[test]
fn the_control_core_does_not_allocate_per_tick() {
    core_ticks_allocate_nothing(Method::Ipm, false);
}

#[test]
fn the_control_core_with_the_flight_recorder_on_does_not_allocate_per_tick() {
    core_ticks_allocate_nothing(Method::Ipm, true);
}

#[test]
fn the_control_core_on_the_active_set_does_not_allocate_per_tick() {
    core_ticks_allocate_nothing(Method::ActiveSet, false);
}

/// 3000 ticks of the contour-MPC preset's control core on `method`; with
/// `record`, the flight recorder on (its writer thread draining to a file),
/// the loop's own records (tick, command) included.
fn core_ticks_allocate_nothing(method: Method, record: bool) {
    let plant = PlantDescription::from_file(&root().join("config/maps.toml")).unwrap();
    let mut cfg = ControllerConfig::from_file(&root().join("config/controller-maps.toml")).unwrap();
    cfg.governor.contour_mpc.solver.method = method;
    let period_ns = cfg.loop_.period_ns();
    let ctx = BuildContext {
        config: &cfg,
        plant: &plant,
        period_s: period_ns as f64 * 1e-9,
        lockstep: false,
    };
    let res: Vec<f64> = plant.outputs.iter().map(|o| o.resolution).collect();
    let lim: Vec<f64> = plant.inputs.iter().map(|i| i.limit).collect();
    let mut core = ControlCore::new(
        2,
        period_ns,
        &res,
        &lim,
        factory::build_estimator(&ctx).unwrap(),
        factory::build_governor(&ctx).unwrap(),
        factory::build_feedback(&ctx).unwrap(),
    );
    let path = std::env::temp_dir().join(format!("loop-alloc-{}.flight", std::process::id()));
    let done = std::sync::atomic::AtomicBool::new(false);
    let writer = record.then(|| {
        let w = flight::file::create(&path, &serde_json::json!({"test": "loop_alloc"})).unwrap();
        let (p, c) = flight::ring::ring(flight::RING_RECORDS);
        core.record_to(flight::tap::Tap::new(p));
        (w, c)
    });
    let mut cmd = ActuatorCommand::default();
    let mut tel = Telemetry::default();
    let mut frame = EncoderFrame {
        n_axes: 2,
        ..Default::default()
    };
    let mut count = [0i64; 2];
    let mut qp_ticks = 0u32;
    let summary = std::thread::scope(|s| {
        // The writer thread with the recording and the trace buffer, as
        // the daemon runs it.
        let writer = writer.map(|(w, c)| {
            let trace = flight::trace::Trace::new(
                flight::trace::TraceSettings {
                    seconds: 1.0,
                    dir: std::env::temp_dir(),
                },
                serde_json::json!({"domain": "loop-alloc"}),
                period_ns,
                flight::trace::capacity(1.0, 10_000.0, 2, period_ns),
            );
            s.spawn(|| flight::writer::drain(c, Some(w), Some(trace), || None, &done))
        });
        let (n, last) = count_allocations(|| {
            for k in 0..3000u64 {
                let t = k * period_ns;
                frame.header = Header::new(Source::SimPlant, 1, k, t);
                // A few edges per axis and tick, walking up and down.
                for (i, ax) in frame.axes[..2].iter_mut().enumerate() {
                    ax.clear_edges();
                    for j in 0..3u64 {
                        count[i] += if (k / 500) % 2 == 0 { 1 } else { -1 };
                        ax.push_edge(Edge {
                            t_ns: t.saturating_sub(300_000 - j * 100_000),
                            count: count[i],
                        });
                    }
                }
                core.ingest(&frame).unwrap();
                let tick = Tick {
                    tick: k,
                    t_ns: t,
                    t_est_ns: t,
                    woke_ns: t,
                    latency_ns: Some(0),
                    stale: false,
                };
                if let Some(tap) = core.flight_mut() {
                    tap.tick(
                        tick.tick,
                        tick.t_ns,
                        tick.t_est_ns,
                        tick.woke_ns,
                        tick.latency_ns,
                        tick.stale,
                    );
                }
                core.step(k, t, t, false, &mut cmd, &mut tel);
                if let Some(tap) = core.flight_mut() {
                    tap.command(&cmd, tel.qp_status);
                }
                core.after_publish(t);
                qp_ticks += u32::from(tel.qp_status != 0);
            }
            cmd
        });
        done.store(true, std::sync::atomic::Ordering::Release);
        assert_eq!(
            n, 0,
            "3000 ticks on {method:?} (recording {record}) allocated {n} times"
        );
        (last, writer.map(|w| w.join().unwrap()))
    });
    let (last, flown) = summary;
    if let Some((f, trace)) = flown {
        let f = f.unwrap();
        assert!(
            trace.unwrap().written.is_empty(),
            "no fault, no dump: no trace"
        );
        assert_eq!(
            (f.commands, f.ticks, f.lost, f.error),
            (3000, 3000, 0, None)
        );
        let file = flight::file::read(&path).unwrap();
        assert_eq!(file.commands_digest(), f.digest);
        // One frame per tick: a frame, two axes, an edge record each.
        let frames = file
            .records
            .iter()
            .filter(|r| r.kind == flight::record::kind::FRAME);
        assert_eq!(frames.count(), 3000);
        let _ = std::fs::remove_file(&path);
    }
    assert!(qp_ticks > 100, "the QP ran on {qp_ticks} ticks only");
    let name = factory::contour_mpc(&ctx).unwrap().backend().name();
    assert_eq!(
        name,
        if method == Method::Ipm {
            "qp"
        } else {
            "active-set"
        }
    );
    assert_eq!(core.counters.frames_received, 3000);
    assert_eq!(core.counters.frames_invalid, 0);
    assert_eq!(last.validate(2), Ok(()));
}
