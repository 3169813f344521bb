//! The control loop allocates nothing once warm (single-threaded; spawning worker threads
//! allocates a little per planner iteration, outside the inner loop).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::Result;
use crate::env::Env;
use crate::env::point_mass::{PointMass, PointMassParams, PointMassTask};

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

/// The system allocator, counting the allocations made on threads that switched counting on.
struct CountingAlloc;

fn note() {
    let _ = COUNTING.try_with(|on| {
        if on.get() {
            let _ = COUNT.try_with(|n| n.set(n.get() + 1));
        }
    });
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged; the counter
// is a const-initialised thread-local `Cell` that never allocates.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded contract.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded contract.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: forwarded contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded contract.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Allocations made by `f` on this thread.
fn allocations(f: impl FnOnce() -> Result<()>) -> Result<usize> {
    COUNT.with(|n| n.set(0));
    COUNTING.with(|on| on.set(true));
    let r = f();
    COUNTING.with(|on| on.set(false));
    r?;
    Ok(COUNT.with(|n| n.get()))
}

#[test]
fn a_warm_control_step_allocates_nothing() -> Result<()> {
    let env = PointMass::new(PointMassParams::default())?;
    let task = PointMassTask::default();
    for planner in [
        PlannerSettings::default(),
        PlannerSettings::RandomShooting(RandomShootingSettings::default()),
    ] {
        let settings = MpcSettings {
            planner,
            rollout: RolloutSettings {
                threads: 1,
                num_particles: 3,
                terminal_weight: 1.0,
                ..Default::default()
            },
        };
        let mut mpc = Mpc::new(&settings, env.spec())?;
        let mut model = Oracle::new(env.clone());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut step = || -> Result<()> {
            mpc.act(&mut model, &task, &[0.1, 0.0], &[0.5], &mut rng)?;
            Ok(())
        };
        step()?; // first call: buffers grow
        // The counter itself works: a fresh vector is one allocation.
        let one = allocations(|| {
            std::hint::black_box(vec![1u8]);
            Ok(())
        })?;
        assert_eq!(one, 1);
        assert_eq!(allocations(|| (0..5).try_for_each(|_| step()))?, 0);
    }
    Ok(())
}

#[test]
fn a_warm_world_model_step_allocates_nothing() -> Result<()> {
    use crate::model::{ModelConfig, WorldModel};
    use crate::plan::{RolloutNoise, WorldDynamics};
    use rand::Rng;

    let mut cfg = ModelConfig::default();
    cfg.network.hidden_width = 16;
    cfg.train.max_epochs = 2;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let xs: Vec<f64> = (0..400).map(|_| rng.random_range(-2.0..2.0)).collect();
    let ys: Vec<f64> = xs.iter().map(|x: &f64| 0.1 * x.sin()).collect();
    let (model, _) = WorldModel::fit(&cfg, &crate::model::Dataset::new(xs, ys, 2, 2)?)?;
    for noise in [RolloutNoise::Full, RolloutNoise::MeanOnly] {
        let mut dynamics = WorldDynamics::new(
            &model,
            crate::plan::world::tests::synthetic_transform(),
            noise,
        )?;
        dynamics.begin_rollout(3, &mut rng)?;
        let states: Vec<f32> = (0..2 * 30).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut next = vec![0.0f32; states.len()];
        let mut scratch = Scratch::default();
        dynamics.step(&states, &[], 3, &mut next, &mut scratch, &mut rng)?; // buffers grow
        let n = allocations(|| {
            (0..5)
                .try_for_each(|_| dynamics.step(&states, &[], 3, &mut next, &mut scratch, &mut rng))
        })?;
        assert_eq!(n, 0, "{noise:?}");
    }
    Ok(())
}
