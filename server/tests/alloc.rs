//! The control loop allocates nothing in a steady-state period: a counting
//! global allocator watches the loop's thread over thousands of periods of
//! the simulated plant, at rest and following a goal, with every controller.
//!
//! What may allocate is named: starting a stage (its path is boxed) and the
//! first periods after a start (the estimator's and the controller's warm-up).
//! The count starts after those.

// A global allocator is an `unsafe impl`; it only forwards to the system's.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use cabletwin::model::{goal_run, goal_spec, Config, Frame, Leg};
use cabletwin::pilot::Pilot;
use cabletwin::plant::SimPlantAdapter;
use cabletwin::runtime::control_loop::{
    Command, ControlLoop, LoopOptions, LoopOutputs, LoopShared,
};
use cabletwin::runtime::latest::Latest;
use cabletwin::runtime::snapshot::Snapshot;
use nalgebra::Vector3;

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// Count this thread's allocations.
    static WATCHED: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if WATCHED.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    WATCHED.with(|w| w.set(true));
    f();
    WATCHED.with(|w| w.set(false));
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

/// Plans `legs` from `from` off the loop, as the API does, and hands the
/// loop its one stage, as the goals thread does.
fn send_goal(
    commands: &crossbeam_channel::Sender<Command>,
    id: u64,
    cfg: &Config,
    gains: &cabletwin::model::Gains,
    from: Vector3<f64>,
    legs: &[Leg],
) {
    let spec = goal_spec(
        gains,
        legs.to_vec(),
        vec![None; legs.len()],
        Frame::Reflector,
    );
    let stages = spec
        .plan(cfg, from, &cabletwin::model::Layout::new(&[]))
        .expect("plan");
    commands
        .send(Command::Run {
            goal: id,
            run: Box::new(goal_run(cfg, stages, Default::default())),
            tap: None,
        })
        .unwrap();
}

#[test]
fn counting_allocator_sees_allocations() {
    // The watch itself works: a Vec on this thread is counted.
    let n = allocations(|| drop(std::hint::black_box(vec![1u8; 64])));
    assert!(n >= 1, "{n}");
}

#[test]
fn a_steady_state_period_allocates_nothing() {
    for controller in cabletwin_core::ControllerKind::ALL {
        let cfg = Config::default().with_controller(controller);
        let gains = cfg.gains.clone();
        let pilot = Pilot::new(&cfg, &gains).expect("controller");
        let plant = Box::new(SimPlantAdapter::new(cfg.clone().validated().unwrap()));
        let state = Arc::new(Latest::new(Snapshot::initial(
            cfg.start_connection_point().into(),
            cfg.start_reflector().into(),
        )));
        let (samples, samples_rx) = crossbeam_channel::bounded(4096);
        let (events, events_rx) = crossbeam_channel::bounded(4096);
        let (commands, commands_rx) = crossbeam_channel::bounded(16);
        // The collector's and the goals thread's part: drain on a thread of its own (not counted).
        let drain = std::thread::spawn(move || {
            let mut n = 0u64;
            loop {
                crossbeam_channel::select! {
                    recv(samples_rx) -> s => match s { Ok(_) => n += 1, Err(_) => break },
                    recv(events_rx) -> e => if e.is_err() { break },
                }
            }
            n
        });
        let mut lp = ControlLoop::new(
            cfg.clone(),
            pilot,
            plant,
            commands_rx,
            LoopOutputs {
                state: state.clone(),
                samples,
                events,
            },
            Arc::new(LoopShared::new()),
            LoopOptions {
                speed: 1.0,
                telemetry_every: 10,
                spin: false,
                debug_hooks: false,
            },
        );
        // Warm up at rest.
        for _ in 0..1000 {
            lp.period(1, 0);
        }
        let at_rest = allocations(|| {
            for _ in 0..3000 {
                lp.period(1, 0);
            }
        });
        assert_eq!(at_rest, 0, "{controller}: allocations while holding");

        // A goal: planned off the loop, as the API does, then followed.
        let start = cfg.start_reflector();
        let legs = [Leg {
            target: start + Vector3::new(0.1, 0.05, 0.0),
            duration: Some(2.0),
        }];
        send_goal(&commands, 1, &cfg, &gains, start, &legs);
        for _ in 0..20 {
            lp.period(1, 0);
        }
        let moving = allocations(|| {
            for _ in 0..3000 {
                lp.period(1, 0);
            }
        });
        assert_eq!(
            moving, 0,
            "{controller}: allocations while following a goal"
        );

        // The first goal over (its end and the next one's start allocate).
        for _ in 0..10_000 {
            if state.get().active_goal.is_none() {
                break;
            }
            lp.period(1, 0);
        }
        // Back, riding through faults: all four beams lost, a stuck
        // encoder, an outlier (injected before the count, acting in it).
        let back = [Leg {
            target: start,
            duration: Some(2.0),
        }];
        send_goal(&commands, 2, &cfg, &gains, legs[0].target, &back);
        use cabletwin_core::faults::{FaultKind, FaultSensor, SensorFault};
        let fault = |sensor, index, kind, start_s| SensorFault {
            sensor,
            index,
            kind,
            start_s,
            duration_s: 0.5,
            magnitude_m: 0.005,
        };
        let mut faults: Vec<SensorFault> = (0..4)
            .map(|i| fault(FaultSensor::Tracker, i, FaultKind::BeamLoss, 0.3))
            .collect();
        faults.push(fault(FaultSensor::Encoder, 1, FaultKind::Stuck, 1.0));
        faults.push(fault(FaultSensor::Tracker, 2, FaultKind::Outlier, 1.6));
        let mut answers = Vec::new();
        for fault in faults {
            let (reply, answer) = tokio::sync::oneshot::channel();
            commands
                .send(Command::InjectFault { fault, reply })
                .unwrap();
            answers.push(answer);
        }
        for _ in 0..20 {
            lp.period(1, 0);
        }
        for mut a in answers {
            assert!(a.try_recv().unwrap().is_ok(), "{controller}: injected");
        }
        let mut degraded = 0;
        let faulty = allocations(|| {
            for _ in 0..2500 {
                lp.period(1, 0);
                degraded += usize::from(state.get().sensors.degraded);
            }
        });
        assert_eq!(
            faulty, 0,
            "{controller}: allocations while riding through faults"
        );
        assert!(
            degraded > 500,
            "{controller}: the faults acted ({degraded} periods)"
        );
        let s = state.get();
        assert!(s.time > 9.0, "the loop ran: t = {}", s.time);
        drop(lp);
        drop(commands);
        assert!(drain.join().unwrap() > 500, "telemetry samples went out");
    }
}
