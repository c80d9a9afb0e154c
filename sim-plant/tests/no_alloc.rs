//! `Plant::advance_to` and the per-frame calls allocate nothing after
//! `Plant::new` (the sim-plant is not the real-time side, but its frame loop
//! should not lean on the allocator either). sim-plant does not depend on
//! the controller crate, so this test binary has its own minimal counting
//! allocator (per thread, like `controller::alloc_count`).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;

use shared_msgs::plant::PlantDescription;
use shared_msgs::{EncoderFrame, PlantTruth};
use sim_plant::Plant;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: every call is forwarded unchanged to `System`; the thread-local
// counter is const-initialised and has no destructor, so touching it never
// allocates or re-enters the allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: `ptr` came from `System` with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn frame_loop_allocates_nothing() {
    // The last case adds an input disturbance (its grid splits the steps).
    for (name, disturbance) in [
        ("maps", 0.0),
        ("pilm", 0.0),
        ("pilm-coarse", 0.0),
        ("pilm-coarse", 0.01),
    ] {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../config/{name}.toml"));
        let mut desc = PlantDescription::from_file(&path).unwrap();
        desc.sim.input_disturbance = disturbance;
        desc.sim.input_disturbance_correlation_s = 1e-3;
        let mut plant = Plant::new(&desc).unwrap();
        let (_, m, _) = plant.dims();
        let mut frame = EncoderFrame::default();
        let mut truth = PlantTruth::default();
        let mut u = [0.0; 4];
        plant.set_time_origin(1_000_000_000);
        let mut t = plant.time_ns();
        let mut step = |k: u64, plant: &mut Plant| {
            // Irregular 60-140 us frames; a drive that moves the stage both
            // ways through many counts; truth every frame.
            t += 60_000 + (k * 7919) % 80_000;
            for (j, v) in u.iter_mut().enumerate().take(m) {
                *v = 0.15 * ((k as f64) * 0.01 + j as f64).sin();
            }
            plant.set_input(&u[..m]);
            for a in &mut frame.axes {
                a.clear_edges();
            }
            plant.advance_to(t, &mut frame);
            plant.truth(&mut truth);
            std::hint::black_box((plant.counts(), plant.measured()));
        };
        for k in 0..100 {
            step(k, &mut plant);
        }
        let before = ALLOCS.with(Cell::get);
        for k in 100..5_100 {
            step(k, &mut plant);
        }
        let n = ALLOCS.with(Cell::get) - before;
        assert!(frame.axes[0].edge_total > 100, "{name}: the stage moved");
        assert_eq!(n, 0, "{name}: {n} allocations in 5000 frames");
    }
}

#[test]
fn the_fault_schedule_allocates_nothing_after_start_up() {
    use sim_plant::faults::{Faults, FrameAction};
    let mut f = Faults::parse(&[
        "drop=3@0.001",
        "duplicate@0.002",
        "reorder@0.003",
        "seq-jump=4611686018427387904@0.004",
        "time-jump=0.5@0.005",
        "count-jump=7@0.006",
        "new-epoch@0.007",
        "no-limits@0.008",
        "no-limits@1",
    ])
    .unwrap();
    let before = ALLOCS.with(Cell::get);
    let mut acted = 0;
    for k in 0..5_000u64 {
        f.poll(k * 100_000);
        acted += u64::from(f.take_new_epoch()) + f.take_seq_jump().min(1);
        acted += u64::from(f.take_time_jump_ns() != 0) + f.take_stall_ns();
        acted += u64::from(f.frame_action() != FrameAction::Publish);
        std::hint::black_box((*f.persistent(), f.take_die()));
    }
    let n = ALLOCS.with(Cell::get) - before;
    assert_eq!(f.persistent().count_offset, 7);
    assert_eq!(acted, 1 + 1 + 1 + 3 + 1 + 1);
    assert_eq!(n, 0, "{n} allocations in 5000 polls");
}
