//! `--fault`: every injected fault is visible on the bus, with the real
//! `sim-plant` binary driven by a fake controller (`common::bus`), each test
//! in its own domain. Lockstep where it can be (deterministic: the fault at
//! 3 ms hits the third frame exactly), real time for the stall and the
//! watchdog.

mod common;

use std::process::Output;
use std::time::{Duration, Instant};

use common::bus::{FakeController, LIMIT, PERIOD_NS};
use shared_msgs::{EncoderFrame, command_flags, frame_flags};

/// The fault time of the lockstep tests: the third frame (t = 3 ms, seq 2).
const AT: &str = "@0.003";

fn lockstep(tag: &str, v0: f64, fault: &str) -> FakeController {
    FakeController::start(tag, "lockstep", v0, &[&format!("{fault}{AT}")])
}

/// A clean exit whose stats line says the fault `spec` (`KIND[=VALUE]`)
/// fired once, and whose stderr names it at 3 ms; returns stdout.
fn assert_injected(out: &Output, spec: &str) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let kind = spec.split('=').next().unwrap();
    assert!(
        stdout.contains(&format!("\"{kind}\":1")) && stdout.contains("\"faults_injected\":{"),
        "{stdout}"
    );
    assert!(
        stderr.contains(&format!("sim-plant: fault injected at 0.003 s: {spec}\n")),
        "{stderr}"
    );
    stdout
}

fn seqs(frames: &[EncoderFrame]) -> Vec<u64> {
    frames.iter().map(|f| f.header.seq).collect()
}

#[test]
fn drop_leaves_a_sequence_gap_and_edge_total_counts_the_lost_edges() {
    let mut fc = lockstep("drop", 1e-3, "drop=3");
    let (frames, truths) = fc.steps(8, 0.0, 0);
    assert_eq!(seqs(&frames), [0, 1, 5, 6, 7], "frames 2, 3, 4 dropped");
    // One edge per ms: the dropped frames' three edges are lost, but counted.
    let (before, after) = (&frames[1].axes[0], &frames[2].axes[0]);
    assert_eq!(after.n_edges, 1);
    assert_eq!(after.edge_total - before.edge_total, 3 + 1);
    assert_eq!(after.count - before.count, 4);
    // The truth is not faulted: every step has one.
    assert_eq!(truths.len(), 8);
    assert_injected(&fc.stop(), "drop=3");
}

#[test]
fn duplicate_publishes_one_frame_twice() {
    let mut fc = lockstep("dup", 1e-3, "duplicate");
    let (frames, _) = fc.steps(5, 0.0, 0);
    assert_eq!(seqs(&frames), [0, 1, 2, 2, 3, 4]);
    assert_eq!(frames[2], frames[3], "the same frame twice");
    assert_injected(&fc.stop(), "duplicate");
}

#[test]
fn reorder_publishes_a_frame_after_its_successor() {
    let mut fc = lockstep("reorder", 1e-3, "reorder");
    let (frames, _) = fc.steps(5, 0.0, 0);
    assert_eq!(seqs(&frames), [0, 1, 3, 2, 4]);
    assert!(
        frames[3].header.t_ns < frames[2].header.t_ns,
        "time goes back"
    );
    assert_injected(&fc.stop(), "reorder");
}

#[test]
fn seq_jump_adds_a_huge_offset_to_the_sequence() {
    let k = 1u64 << 62;
    let mut fc = lockstep("seqjump", 1e-3, &format!("seq-jump={k}"));
    let (frames, _) = fc.steps(4, 0.0, 0);
    assert_eq!(seqs(&frames), [0, 1, 2 + k, 3 + k]);
    assert_injected(&fc.stop(), "seq-jump=4611686018427387904");
}

#[test]
fn time_jump_stamps_one_frame_in_the_future() {
    let mut fc = lockstep("timejump", 1e-3, "time-jump=0.5");
    let (frames, _) = fc.steps(4, 0.0, 0);
    let t: Vec<u64> = frames.iter().map(|f| f.header.t_ns).collect();
    let ms = PERIOD_NS;
    assert_eq!(t, [ms, 2 * ms, 3 * ms + 500_000_000, 4 * ms]);
    assert_injected(&fc.stop(), "time-jump=0.5");
}

#[test]
fn count_jump_moves_the_count_without_an_edge() {
    // At rest: no edge at all, the count sits at 0 until the jump.
    let mut fc = lockstep("countjump", 0.0, "count-jump=1000000");
    let (frames, _) = fc.steps(4, 0.0, 0);
    let counts: Vec<i64> = frames.iter().map(|f| f.axes[0].count).collect();
    assert_eq!(counts, [0, 0, 1_000_000, 1_000_000]);
    for f in &frames {
        assert_eq!(f.axes[0].n_edges, 0);
        assert_eq!(f.axes[0].edge_total, 0);
        assert_eq!(f.validate(1), Ok(()), "structurally fine, physically not");
    }
    assert_injected(&fc.stop(), "count-jump=1000000");
}

#[test]
fn count_jump_shifts_the_edges_with_the_count() {
    // Moving: the frame's edges carry the offset too, so the frame still
    // validates on its own; only the step from the previous frame is wrong.
    let mut fc = lockstep("countjump-mv", 1e-3, "count-jump=-50");
    let (frames, _) = fc.steps(4, 0.0, 0);
    let (prev, jump) = (&frames[1].axes[0], &frames[2].axes[0]);
    assert_eq!(jump.n_edges, 1);
    assert_eq!(jump.edges()[0].count, jump.count);
    assert_eq!(jump.count - prev.count, 1 - 50);
    assert_eq!(frames[2].validate(1), Ok(()));
    assert_injected(&fc.stop(), "count-jump=-50");
}

#[test]
fn new_epoch_restarts_sequence_and_edge_total_with_a_fresh_count() {
    let mut fc = lockstep("epoch", 1e-3, "new-epoch");
    let (frames, truths) = fc.steps(5, 0.0, 0);
    assert_eq!(seqs(&frames), [0, 1, 0, 1, 2]);
    let (old, new) = (&frames[1], &frames[2]);
    assert_ne!(new.header.epoch, old.header.epoch);
    assert_ne!(new.header.epoch, 0);
    assert_eq!(frames[4].header.epoch, new.header.epoch);
    assert_eq!(truths[2].header.epoch, new.header.epoch);
    // A restarted bridge: no history in its first frame, the absolute
    // count read fresh, no command applied yet.
    assert_eq!(new.axes[0].edge_total, 0);
    assert_eq!(new.axes[0].n_edges, 0);
    assert_eq!(new.axes[0].count, old.axes[0].count + 1);
    assert_eq!(new.command_seq, u64::MAX);
    assert_eq!(frames[3].axes[0].edge_total, 1);
    assert_eq!(frames[3].command_seq, 4);
    // Time goes on.
    assert_eq!(new.header.t_ns, 3 * PERIOD_NS);
    assert_injected(&fc.stop(), "new-epoch");
}

#[test]
fn wrong_mode_flips_the_lockstep_flag() {
    let mut fc = lockstep("mode", 1e-3, "wrong-mode");
    let (frames, _) = fc.steps(4, 0.0, 0);
    let lockstep: Vec<bool> = frames
        .iter()
        .map(|f| f.flags & frame_flags::LOCKSTEP != 0)
        .collect();
    assert_eq!(lockstep, [true, true, false, false]);
    assert_injected(&fc.stop(), "wrong-mode");
}

#[test]
fn plant_fault_sets_the_fault_flag() {
    let mut fc = lockstep("pfault", 1e-3, "plant-fault");
    let (frames, _) = fc.steps(4, 0.0, 0);
    let fault: Vec<bool> = frames
        .iter()
        .map(|f| f.flags & frame_flags::FAULT != 0)
        .collect();
    assert_eq!(fault, [false, false, true, true]);
    assert_injected(&fc.stop(), "plant-fault");
}

#[test]
fn no_echo_keeps_command_seq_at_max() {
    let mut fc = lockstep("echo", 1e-3, "no-echo");
    let (frames, truths) = fc.steps(4, 0.0, 0);
    let echo: Vec<u64> = frames.iter().map(|f| f.command_seq).collect();
    assert_eq!(echo, [1, 2, u64::MAX, u64::MAX]);
    // The truth still says what is applied.
    assert_eq!(truths[3].command_seq, 4);
    assert_injected(&fc.stop(), "no-echo");
}

#[test]
fn no_limits_applies_commands_beyond_the_input_limit() {
    let mut fc = lockstep("limits", 0.0, "no-limits");
    let (_, truths) = fc.steps(4, 5.0, 0);
    let u: Vec<f64> = truths.iter().map(|t| t.u[0]).collect();
    // Clamped to the plant file's limit before, as given after.
    assert_eq!(u, [LIMIT, LIMIT, 5.0, 5.0]);
    let stdout = assert_injected(&fc.stop(), "no-limits");
    assert!(stdout.contains("\"commands_clamped\":4"), "{stdout}");
}

#[test]
fn ignore_safe_stop_applies_the_voltage_under_safe_stop() {
    let mut fc = lockstep("safestop", 0.0, "ignore-safe-stop");
    let (frames, truths) = fc.steps(4, 0.5, command_flags::SAFE_STOP);
    let u: Vec<f64> = truths.iter().map(|t| t.u[0]).collect();
    assert_eq!(u, [0.0, 0.0, 0.5, 0.5]);
    let safe: Vec<bool> = frames
        .iter()
        .map(|f| f.flags & frame_flags::SAFE_STOP != 0)
        .collect();
    assert_eq!(safe, [true, true, false, false]);
    assert_injected(&fc.stop(), "ignore-safe-stop");
}

#[test]
fn ignore_commands_keeps_the_last_command_held() {
    let mut fc = lockstep("ignore", 0.0, "ignore-commands");
    let (mut frames, mut truths) = fc.steps(2, 0.1, 0);
    let (f2, t2) = fc.steps(3, 0.7, 0);
    frames.extend(f2);
    truths.extend(t2);
    let u: Vec<f64> = truths.iter().map(|t| t.u[0]).collect();
    assert_eq!(
        u,
        [0.1, 0.1, 0.1, 0.1, 0.1],
        "the new voltage is never applied"
    );
    // Lockstep: the commands still clock the plant, the echo stays.
    let echo: Vec<u64> = frames.iter().map(|f| f.command_seq).collect();
    assert_eq!(echo, [1, 2, 2, 2, 2]);
    assert_eq!(frames[4].header.t_ns, 5 * PERIOD_NS);
    let stdout = assert_injected(&fc.stop(), "ignore-commands");
    assert!(stdout.contains("\"commands_ignored\":3"), "{stdout}");
}

#[test]
fn die_exits_at_once_without_a_report() {
    let mut fc = lockstep("die", 1e-3, "die");
    assert!(fc.step(0.0, 0).is_some());
    assert!(fc.step(0.0, 0).is_some());
    assert!(fc.step(0.0, 0).is_none(), "the plant answered after dying");
    let out = fc.wait_exit();
    assert_eq!(out.status.code(), Some(137));
    assert!(out.stdout.is_empty(), "a stats line after a crash");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("fault injected at 0.003 s: die"),
        "{stderr}"
    );
}

#[test]
fn stall_in_lockstep_delays_the_answer() {
    let mut fc = lockstep("stall-ls", 1e-3, "stall=0.3");
    fc.steps(2, 0.0, 0);
    let t = Instant::now();
    let s = fc.step(0.0, 0).unwrap();
    let waited = t.elapsed();
    eprintln!("stalled step answered after {waited:?}");
    assert!(waited >= Duration::from_millis(300), "{waited:?}");
    assert_eq!(seqs(&s.frames), [2], "the answer comes, late");
    assert_injected(&fc.stop(), "stall=0.3");
}

#[test]
fn stall_in_real_time_stops_the_frames_then_resumes() {
    let mut fc = FakeController::start("stall-rt", "realtime", 1e-3, &["stall=0.3@0.2"]);
    let mut frames = Vec::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(900) {
        fc.write(0.0, 0);
        fc.receive_frames(&mut frames);
        std::thread::sleep(Duration::from_millis(2));
    }
    let out = fc.stop();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("\"stall\":1"), "{stdout}");
    // The largest gap in frame time and in arrival.
    let (i, gap) = frames
        .windows(2)
        .map(|w| w[1].1.header.t_ns - w[0].1.header.t_ns)
        .enumerate()
        .max_by_key(|&(_, g)| g)
        .unwrap();
    let arrival = frames[i + 1].0 - frames[i].0;
    eprintln!(
        "stall: {} frames, largest gap {:.1} ms of frame time, {arrival:?} of arrival, after frame {i}",
        frames.len(),
        gap as f64 * 1e-6
    );
    assert!(gap >= 290_000_000, "no stall of about 0.3 s: {gap} ns");
    assert!(i > 50, "frames before the stall");
    assert!(frames.len() - i > 50, "frames after the stall");
    // Resumed with consecutive sequence numbers: a stall loses no frame
    // number, the plant propagates the whole time in one step.
    assert_eq!(frames[i + 1].1.header.seq, frames[i].1.header.seq + 1);
    assert!(stdout.contains("\"overruns\":"), "{stdout}");
}

/// Real time: one command of 0.1 V, then silence for 0.3 s (the watchdog
/// is 20 ms). Returns (any frame flagged WATCHDOG, the last truth's u).
fn silent_controller(tag: &str, faults: &[&str]) -> (bool, f64, String) {
    let mut fc = FakeController::start(tag, "realtime", 0.0, faults);
    fc.write(0.1, 0);
    let mut frames = Vec::new();
    let start = Instant::now();
    let mut applied = false;
    let mut truth = None;
    while start.elapsed() < Duration::from_millis(400) {
        fc.receive_frames(&mut frames);
        if let Some(t) = fc.latest_truth() {
            applied |= t.command_seq == 1;
            truth = Some(t);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(applied, "the command was never applied");
    let watchdog = frames
        .iter()
        .any(|(_, f)| f.flags & frame_flags::WATCHDOG != 0 && f.command_seq == 1);
    let out = fc.stop();
    (
        watchdog,
        truth.unwrap().u[0],
        String::from_utf8_lossy(&out.stdout).to_string(),
    )
}

#[test]
fn no_watchdog_holds_the_last_command_forever() {
    // Without the fault the watchdog trips: the comparison can fail.
    let (tripped, u, stdout) = silent_controller("wd-on", &[]);
    assert!(tripped && u == 0.0, "the watchdog did not trip: u = {u}");
    assert!(stdout.contains("\"watchdog_trips\":1"), "{stdout}");
    let (tripped, u, stdout) = silent_controller("wd-off", &["no-watchdog"]);
    assert!(!tripped, "the watchdog tripped");
    assert_eq!(u, 0.1);
    assert!(
        stdout.contains("\"watchdog_trips\":0") && stdout.contains("\"no-watchdog\":1"),
        "{stdout}"
    );
}

#[test]
fn ignore_commands_in_real_time_stops_following_and_the_watchdog_still_runs() {
    // The controller commands 0.1 V, then (after the fault at 0.2 s) 0.5 V,
    // every 2 ms. The plant never applies the 0.5 V; its watchdog, fed by
    // applied commands only, trips unless `no-watchdog` is given too.
    for (tag, faults, tripped) in [
        ("ign-rt", &["ignore-commands@0.2"][..], true),
        (
            "ign-rt-nowd",
            &["ignore-commands@0.2", "no-watchdog"][..],
            false,
        ),
    ] {
        let mut fc = FakeController::start(tag, "realtime", 0.0, faults);
        let (mut frames, mut truths) = (Vec::new(), Vec::new());
        let start = Instant::now();
        let mut first = None;
        let mut first_new_seq = None;
        while first.is_none_or(|t: Instant| t.elapsed() < Duration::from_millis(600)) {
            assert!(start.elapsed() < Duration::from_secs(20), "no frames");
            let late = first.is_some_and(|t: Instant| t.elapsed() > Duration::from_millis(300));
            fc.write(if late { 0.5 } else { 0.1 }, 0);
            if late && first_new_seq.is_none() {
                first_new_seq = Some(fc.seq);
            }
            fc.receive_frames(&mut frames);
            fc.receive_truths(&mut truths);
            if first.is_none() && !frames.is_empty() {
                first = Some(Instant::now());
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let out = fc.stop();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(stdout.contains("\"ignore-commands\":1"), "{tag}: {stdout}");
        assert!(
            truths.iter().any(|t| t.u[0] == 0.1),
            "{tag}: 0.1 V never applied"
        );
        assert!(
            truths.iter().all(|t| t.u[0] != 0.5),
            "{tag}: 0.5 V was applied"
        );
        let new = first_new_seq.unwrap();
        assert!(
            frames
                .iter()
                .all(|(_, f)| f.command_seq < new || f.command_seq == u64::MAX),
            "{tag}: a command after the fault was echoed"
        );
        let last = truths.last().unwrap().u[0];
        let watchdog = frames
            .iter()
            .any(|(_, f)| f.flags & frame_flags::WATCHDOG != 0 && f.command_seq != u64::MAX);
        assert_eq!(watchdog, tripped, "{tag}");
        assert_eq!(last, if tripped { 0.0 } else { 0.1 }, "{tag}");
    }
}
