//! iCEM internals: population decay, kept and shifted elites, the mean sample, warm start, reset.

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

/// Records every batch it is asked to cost; the cost is the distance to a ramp.
#[derive(Default)]
struct Recorder {
    batches: Vec<(Vec<f32>, Vec<f32>)>,
}

impl Objective for Recorder {
    fn evaluate(
        &mut self,
        sequences: &[f32],
        horizon: usize,
        costs: &mut [f32],
        _rng: &mut dyn RngCore,
    ) -> Result<()> {
        for (c, s) in costs.iter_mut().zip(sequences.chunks_exact(horizon)) {
            *c = s
                .iter()
                .enumerate()
                .map(|(t, u)| (u - 0.1 * t as f32).powi(2))
                .sum();
        }
        self.batches.push((sequences.to_vec(), costs.to_vec()));
        Ok(())
    }
}

fn planner(settings: IcemSettings) -> Result<Icem> {
    Icem::new(settings, ActionBounds::new(vec![-1.0], vec![1.0])?)
}

/// The `n` lowest-cost rows of a recorded batch, best first.
fn best_rows(batch: &(Vec<f32>, Vec<f32>), h: usize, n: usize) -> Vec<f32> {
    let mut idx: Vec<usize> = (0..batch.1.len()).collect();
    idx.sort_by(|&i, &j| batch.1[i].total_cmp(&batch.1[j]));
    idx[..n]
        .iter()
        .flat_map(|&i| batch.0[i * h..(i + 1) * h].iter().copied())
        .collect()
}

#[test]
fn populations_decay_and_elites_are_kept_within_and_across_steps() -> Result<()> {
    let h = 8;
    let mut icem = planner(IcemSettings {
        horizon: h,
        execute: Execute::Best,
        ..Default::default()
    })?;
    let mut rec = Recorder::default();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    icem.plan(&mut rec, &mut rng)?;
    let sizes: Vec<usize> = rec.batches.iter().map(|b| b.1.len()).collect();
    assert_eq!(sizes, [100, 80, 64]);
    // Iteration 2 evaluates the 3 best of iteration 1 after its 77 fresh samples.
    assert_eq!(
        &rec.batches[1].0[77 * h..80 * h],
        &best_rows(&rec.batches[0], h, 3)[..]
    );
    // The last iteration also evaluates the mean (last row); with execute-best the chosen
    // sequence is the best of that batch.
    assert_eq!(icem.sequence(), &best_rows(&rec.batches[2], h, 1)[..]);
    // Across steps: the kept elites arrive shifted by one step, holding their last action.
    let elites = best_rows(&rec.batches[2], h, 3);
    icem.plan(&mut rec, &mut rng)?;
    let shifted = &rec.batches[3].0[97 * h..100 * h];
    for (e, s) in elites.chunks(h).zip(shifted.chunks(h)) {
        assert_eq!(&s[..h - 1], &e[1..]);
        assert_eq!(s[h - 1], e[h - 1]);
    }
    Ok(())
}

#[test]
fn the_mean_is_a_sample_of_the_last_iteration() -> Result<()> {
    // One iteration from a cold start: the mean is the midpoint of [0, 1], evaluated last.
    let mut icem = Icem::new(
        IcemSettings {
            horizon: 4,
            num_iterations: 1,
            ..Default::default()
        },
        ActionBounds::new(vec![0.0], vec![1.0])?,
    )?;
    let mut rec = Recorder::default();
    icem.plan(&mut rec, &mut ChaCha8Rng::seed_from_u64(1))?;
    assert_eq!(&rec.batches[0].0[99 * 4..], &[0.5; 4]);
    // Every other row is clipped noise, not the mean.
    assert!(rec.batches[0].0[..99 * 4].chunks(4).all(|r| r != [0.5; 4]));
    assert!(rec.batches[0].0.iter().all(|u| (0.0..=1.0).contains(u)));
    Ok(())
}

#[test]
fn warm_start_shifts_the_mean_and_reset_forgets_it() -> Result<()> {
    let h = 6;
    let settings = IcemSettings {
        horizon: h,
        execute: Execute::Mean,
        ..Default::default()
    };
    let mut icem = planner(settings.clone())?;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    icem.plan(&mut Recorder::default(), &mut rng)?;
    let chosen = icem.sequence().to_vec();
    assert_eq!(&icem.mean[..h - 1], &chosen[1..]);
    assert_eq!(icem.mean[h - 1], 0.0);
    // Without warm start the mean restarts from the midpoint.
    let mut cold = planner(IcemSettings {
        warm_start: false,
        ..settings.clone()
    })?;
    cold.plan(&mut Recorder::default(), &mut rng)?;
    assert!(cold.mean.iter().all(|&m| m == 0.0));
    // After reset, a planner repeats a fresh planner's first step exactly.
    icem.reset();
    let again = icem
        .plan(&mut Recorder::default(), &mut ChaCha8Rng::seed_from_u64(2))?
        .to_vec();
    assert_eq!(again, chosen[..1]);
    assert_eq!(icem.sequence(), &chosen[..]);
    Ok(())
}
