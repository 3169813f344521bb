//! The end-of-episode merge tests between a candidate and a memory block (DESIGN.md §4): the
//! Gaussian-process Bayes factor (the default, [`MergeTest::GpBayesFactor`], computed in
//! `memory::same_function`), the held-out likelihood-ratio test ([`MergeTest::HeldOut`]) and the
//! bidirectional chi^2 test in three variants.
//!
//! The chi^2 test. Forward: the candidate's mean predictions on the block's inputs, against the
//! block's joint predictive there: T = r^T C_j^-1 r with r = m_c - m_j, T ~ chi^2(n_j p) if
//! the candidate's means were a draw from the block's predictive. Backward: the same with the
//! roles swapped.
//! C is handled through Woodbury and the determinant lemma, so a test on 10^4 transitions costs
//! a (d p)^3 factorisation, not an (n p)^3 one.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF, Normal};

use crate::model::blr::{EpistemicTerm, mahalanobis_low_rank};
use crate::model::{Dataset, Predictive, WorldModel};
use crate::{Error, Result};

/// Which covariance the test uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MergeTest {
    /// The seed's test: C is the tested model's joint predictive only, ignoring the other
    /// model's own uncertainty about its means.
    Literal,
    /// C also includes the other model's epistemic covariance on the same inputs: a candidate
    /// trained on one short episode is not penalised for extrapolating where it has no data.
    BothEpistemic,
    /// [`MergeTest::BothEpistemic`] on the inputs inside both models' data only: a row of one
    /// model's data counts when the other model's leverage there
    /// ([`WorldModel::leverage`]) is at most the largest over that model's own training inputs.
    /// Outside that hull a model's means are extrapolations that its own uncertainty does not
    /// cover (measured: the epistemic variance of a 100-transition model falls short of its
    /// error on another episode of the same arm by an order of magnitude), so comparing them
    /// there splits one environment into several blocks. A direction with no shared rows has
    /// no evidence of sameness: its p-value is 0.
    Supported,
    /// A two-fold held-out likelihood-ratio test (Vuong 1989) instead of the chi^2 statistic:
    /// the episode is split into halves; a model trained on one half and the block's model
    /// both predict the other half, and the per-row log-density differences
    /// `d_i = log p_block(y_i) - log p_half(y_i)` give `z = sqrt(n) mean(d) / sd(d)`, with the
    /// p-value `Phi(z)`: small only when the block predicts the episode significantly worse
    /// than the episode itself does. Forward and backward are the two folds. Where the chi^2
    /// tests compare two models' means against covariances that neither model has calibrated
    /// off its data, this compares how well each explains data that neither trained on. The
    /// default before [`MergeTest::GpBayesFactor`]; its tolerance and start check are in the
    /// arm's units (docs/EXPERIMENTS.md).
    HeldOut,
    /// The Bayes factor of one smooth function for the block's and the episode's transitions
    /// against two, under a Gaussian process whose hyperparameters each hypothesis fits by its
    /// own evidence (`memory::same_function`): the block passes when one function is the more
    /// probable at prior odds of one, and of several passing blocks the one with the largest
    /// factor is chosen. No tolerance, no unit; it reads the transitions only, so it needs no
    /// Bayesian last layer (an ensemble memory runs it too). The default (docs/EXPERIMENTS.md,
    /// "One smooth function or two").
    #[default]
    GpBayesFactor,
}

impl MergeTest {
    /// The setting's name, as in a config file (`held_out`, `literal`, ...).
    pub fn name(self) -> &'static str {
        match self {
            MergeTest::Literal => "literal",
            MergeTest::BothEpistemic => "both_epistemic",
            MergeTest::Supported => "supported",
            MergeTest::HeldOut => "held_out",
            MergeTest::GpBayesFactor => "gp_bayes_factor",
        }
    }
}

/// Both directions of the test against one block (for [`MergeTest::HeldOut`]: the two folds,
/// see [`held_out_test`]); also the record of the test in the run's `summary.json` (fields in
/// this order; a non-finite number is written `null` and read back as NaN).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChiSquareTest {
    /// The block tested against.
    pub block: usize,
    /// T of the candidate's means on the block's inputs under the block's joint predictive, or
    /// the first fold's Vuong z (`held_out`).
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub stat_forward: f64,
    /// T of the block's means on the candidate's inputs under the candidate's joint
    /// predictive, or the second fold's z.
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub stat_backward: f64,
    /// Degrees of freedom n_block p (only the rows compared: see [`MergeTest::Supported`]), or
    /// the first fold's held-out rows.
    pub dof_forward: usize,
    /// Degrees of freedom n_candidate p, or the second fold's held-out rows.
    pub dof_backward: usize,
    /// Survival function of chi^2(dof_forward) at stat_forward, or Phi(z) of the first fold.
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub p_forward: f64,
    /// Survival function of chi^2(dof_backward) at stat_backward, or Phi(z) of the second fold.
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub p_backward: f64,
    /// How well the block explains the candidate, larger is better: for `held_out` the mean
    /// over the two folds of the mean per-transition log-density difference (nats), for the
    /// chi^2 tests minus the larger `T / dof`.
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub effect: f64,
    /// `held_out` with a start check: the mean log-density difference (nats per transition)
    /// over the episode's first transitions; the block passes only if it is at least minus the
    /// tolerance. `None` (absent from the JSON) otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_effect: Option<f64>,
    /// `held_out`: the block's own mean log-density of the rows it was tested on (nats per
    /// transition, both folds' held-out rows): its value depends on the state's units, a
    /// difference between two blocks on the same rows does not. What
    /// [`crate::memory::BlockChoice::Likelihood`] chooses by. `None` (absent from the JSON)
    /// for the chi^2 tests and an untestable block.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log_density: Option<f64>,
    /// `gp_bayes_factor`: log p(block, episode | one function) - log p(block) - log p(episode)
    /// (nats, the whole episode); the p-values are then the posterior probability of one
    /// function at prior odds one, `1 / (1 + e^-log_bf)`. `None` (absent from the JSON)
    /// otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log_bayes_factor: Option<f64>,
    /// `gp_bayes_factor` against [`super::Alternative::SomeOutputs`]: then `log_bayes_factor`
    /// holds the log odds of one function for every output against two for some. `None`
    /// (absent from the JSON) for the default alternative and the other tests.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alternative: Option<super::Alternative>,
    /// `gp_bayes_factor`: each output's log Bayes factor of one function against two (nats,
    /// in the targets' order; they sum to the factor for every output), so a record shows
    /// which outputs agreed. `None` (absent from the JSON) otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub per_output: Option<Vec<f64>>,
    /// Why the block could not be tested (its predictive is not finite on the episode's
    /// rows, e.g. far outside its data): it fails. `None` (absent from the JSON) otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault: Option<String>,
}

impl ChiSquareTest {
    /// The record of a block that could not be tested (`fault` says why): it fails, ranks
    /// last (effect -inf) and its statistics are NaN.
    pub fn untestable(block: usize, fault: String) -> Self {
        Self {
            block,
            stat_forward: f64::NAN,
            stat_backward: f64::NAN,
            dof_forward: 0,
            dof_backward: 0,
            p_forward: 0.0,
            p_backward: 0.0,
            effect: f64::NEG_INFINITY,
            start_effect: None,
            log_density: None,
            log_bayes_factor: None,
            alternative: None,
            per_output: None,
            fault: Some(fault),
        }
    }

    /// The record of [`MergeTest::GpBayesFactor`] against `block`: `same`'s factor, its
    /// posterior probability as both p-values, its rows as the degrees of freedom, and the
    /// factor per candidate transition as the effect.
    pub fn bayes_factor(
        block: usize,
        same: &super::SameFunction,
        alternative: super::Alternative,
    ) -> Self {
        let odds = same.log_odds(alternative);
        let p = 1.0 / (1.0 + (-odds).exp());
        Self {
            block,
            stat_forward: odds,
            stat_backward: odds,
            dof_forward: same.rows[0],
            dof_backward: same.rows[1],
            p_forward: p,
            p_backward: p,
            effect: odds / same.rows[1] as f64,
            start_effect: None,
            log_density: None,
            log_bayes_factor: Some(odds),
            alternative: (alternative != super::Alternative::EveryOutput).then_some(alternative),
            per_output: Some(same.per_output.clone()),
            fault: None,
        }
    }

    /// The smaller of the two p-values.
    pub fn min_p(&self) -> f64 {
        self.p_forward.min(self.p_backward)
    }

    /// Whether the block passes: both p-values above `threshold` and, where there is a start
    /// check, a start effect of at least `-tolerance`; or a start effect of at least 0 (the
    /// block explains the episode's start, where it has data of its own, as well as the
    /// episode's own model does, whatever it does where it extrapolates).
    pub fn passes(&self, threshold: f64, tolerance: f64) -> bool {
        self.verdict(threshold, tolerance).is_ok()
    }

    /// Why the block passes (`Ok`) or fails (`Err`), in words that name the rule that decided
    /// and its numbers (see [`ChiSquareTest::passes`]).
    pub fn verdict(&self, threshold: f64, tolerance: f64) -> std::result::Result<String, String> {
        if let Some(fault) = &self.fault {
            return Err(format!("it could not be tested: {fault}"));
        }
        if let Some(bf) = self.log_bayes_factor {
            let against = match self.alternative {
                Some(super::Alternative::SomeOutputs) => "two for some of the outputs",
                _ => "two",
            };
            let outputs = self.per_output.as_ref().map_or(String::new(), |b| {
                let each: Vec<String> = b.iter().map(|v| format!("{v:+.1}")).collect();
                format!("; per output {}", each.join(" "))
            });
            let why = format!(
                "the log Bayes factor of one function for its {} and the episode's {} \
                 transitions against {against} is {bf:+.1} nats ({:+.2} per transition{outputs}): \
                 one function's posterior probability at prior odds one is {:.3}",
                self.dof_forward, self.dof_backward, self.effect, self.p_forward
            );
            return if self.p_forward > threshold {
                Ok(format!("{why}, above {threshold}"))
            } else {
                Err(format!("{why}, not above {threshold}"))
            };
        }
        let folds = format!(
            "p-values {:.3} (forward) and {:.3} (backward)",
            self.p_forward, self.p_backward
        );
        match self.start_effect {
            Some(e) if e >= 0.0 => Ok(format!(
                "its first transitions are explained at least as well as by the episode's own \
                 model ({e:+.1} nats each), which passes whatever the folds say ({folds})"
            )),
            Some(e) if e < -tolerance => Err(format!(
                "its first transitions fall short of the episode's own model by {:.1} nats \
                 each, more than the tolerance {tolerance} ({folds})",
                -e
            )),
            start => {
                let start = start.map_or(String::new(), |e| {
                    format!(
                        "; its first transitions fall short by {:.1} nats each, within the \
                         tolerance {tolerance}",
                        -e
                    )
                });
                if self.min_p() > threshold {
                    Ok(format!("both {folds} exceed {threshold}{start}"))
                } else {
                    Err(format!("{folds}: not both above {threshold}{start}"))
                }
            }
        }
    }

    /// The quantity [`ChiSquareTest::compare`] ranks blocks by, in words.
    pub fn ranking(&self, test: MergeTest) -> String {
        match (test, self.start_effect) {
            (MergeTest::HeldOut, Some(e)) => format!(
                "by its start effect {e:+.1} nats per transition, then its mean effect {:+.1}",
                self.effect
            ),
            (MergeTest::HeldOut, None) => {
                format!("by its mean effect {:+.1} nats per transition", self.effect)
            }
            (MergeTest::GpBayesFactor, _) => {
                format!("by its log Bayes factor {:+.1} nats", self.stat_forward)
            }
            _ => format!(
                "by its smaller p-value {:.3e}, then its effect {:+.3}",
                self.min_p(),
                self.effect
            ),
        }
    }

    /// Orders blocks that pass by how well. For `held_out` every passing block is acceptable
    /// (the p-values of good blocks saturate at 1) and the one that explains the episode best
    /// is chosen: by [`ChiSquareTest::start_effect`] where there is a start check (there every
    /// block has data of its own, so a vague block gains nothing by being vague), then by
    /// [`ChiSquareTest::effect`]. For the chi^2 tests by the smaller p-value, then the effect.
    pub fn compare(&self, other: &Self, test: MergeTest) -> std::cmp::Ordering {
        let start = |t: &Self| t.start_effect.unwrap_or(f64::NEG_INFINITY);
        match test {
            MergeTest::HeldOut => start(self)
                .total_cmp(&start(other))
                .then(self.effect.total_cmp(&other.effect)),
            MergeTest::GpBayesFactor => self.stat_forward.total_cmp(&other.stat_forward),
            MergeTest::Literal | MergeTest::BothEpistemic | MergeTest::Supported => self
                .min_p()
                .total_cmp(&other.min_p())
                .then(self.effect.total_cmp(&other.effect)),
        }
    }
}

/// chi^2 survival function P(X > t), X ~ chi^2(dof).
pub fn chi2_sf(t: f64, dof: usize) -> Result<f64> {
    if dof == 0 {
        return Err(Error::config(
            "chi-square test",
            "no degrees of freedom (empty data)",
        ));
    }
    if !t.is_finite() {
        return Err(Error::non_finite("chi-square statistic"));
    }
    let dist =
        ChiSquared::new(dof as f64).map_err(|e| Error::config("chi-square test", e.to_string()))?;
    Ok(dist.sf(t.max(0.0)))
}

/// The inputs of `data` (n x D) inside the hull of `other`'s training data `other_data`.
fn supported_inputs(data: &Dataset, other: &WorldModel, other_data: &Dataset) -> Result<Vec<f64>> {
    let bound = other
        .leverage(other_data.inputs())?
        .into_iter()
        .fold(0.0f64, f64::max);
    let lev = other.leverage(data.inputs())?;
    let dim = data.input_dim();
    Ok(data
        .inputs()
        .chunks_exact(dim)
        .zip(lev)
        .filter(|(_, h)| *h <= bound)
        .flat_map(|(x, _)| x.iter().copied())
        .collect())
}

/// What [`MergeTest::HeldOut`] compares a block's predictive of an episode's held-out half
/// with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeldOutReference {
    /// The episode's own half-models: each half's model (its own network and last layer)
    /// predicts the other half (the default).
    #[default]
    Halves,
    /// The block's own network with a Bayesian last layer fitted on the other half
    /// ([`HeldOutFolds::on_features`], [`reference_on_features`]): the block and its reference
    /// differ only in the rows their last layers were fitted on, so a block whose network was
    /// trained on more data (shared features) gains nothing from that alone.
    BlockFeatures,
    /// The block's own network with that last layer's prior: the prior scale and output
    /// covariance the evidence chose on the other half, no row of the episode seen (a
    /// measurement option, docs/EXPERIMENTS.md, "The unit-free test as the default: measured,
    /// not kept"). A block passes a half when it predicts it better than its own features do
    /// knowing nothing of the episode.
    BlockPrior,
}

impl HeldOutReference {
    /// Whether the reference is on the block's own network (every option but `halves`).
    pub fn on_block_network(self) -> bool {
        self != Self::Halves
    }

    /// The config's name of the option.
    pub fn name(self) -> &'static str {
        match self {
            Self::Halves => "halves",
            Self::BlockFeatures => "block_features",
            Self::BlockPrior => "block_prior",
        }
    }
}

/// Settings of [`MergeTest::HeldOut`] (see the fields of the same names in
/// [`crate::memory::MemoryConfig`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeldOutSettings {
    /// Student-t degrees of freedom of the densities (`None`: Gaussian).
    pub student_dof: Option<f64>,
    /// The margin delta, nats per transition (>= 0).
    pub tolerance: f64,
    /// The episode's first transitions checked on their own (0: no start check).
    pub start_rows: usize,
}

/// The two halves of an episode and, for each, the per-row predictive log-densities of a model
/// trained on the other half: the reference of [`MergeTest::HeldOut`], built once per episode
/// and tested against every block.
pub struct HeldOutFolds {
    /// The held-out half of the forward (the second half) and of the backward fold (the first).
    held: [Dataset; 2],
    /// Its per-row log-densities under the model of the other half.
    own: [Vec<f64>; 2],
    settings: HeldOutSettings,
}

impl HeldOutFolds {
    /// The folds `(held-out half, model trained on the other half)`: the second half then the
    /// first; densities as [`WorldModel::row_log_likelihoods`].
    pub fn new(folds: [(Dataset, WorldModel); 2], settings: HeldOutSettings) -> Result<Self> {
        let [(forward, forward_model), (backward, backward_model)] = folds;
        check_folds(&settings, [&forward, &backward])?;
        let dof = settings.student_dof;
        let own = [
            forward_model.row_log_likelihoods(forward.inputs(), forward.targets(), dof)?,
            backward_model.row_log_likelihoods(backward.inputs(), backward.targets(), dof)?,
        ];
        Ok(Self {
            held: [forward, backward],
            own,
            settings,
        })
    }

    /// The folds of episode `data` ([`halves`]) with no reference of their own: for
    /// [`HeldOutReference::BlockFeatures`], whose reference [`HeldOutFolds::on_features`] fits
    /// on each block's network, so no half-model is trained; [`HeldOutFolds::reference`] is
    /// NaN.
    pub fn unreferenced(data: &Dataset, settings: HeldOutSettings) -> Result<Self> {
        let [first, second] = halves(data)?;
        check_folds(&settings, [&second, &first])?;
        let own = [vec![f64::NAN; second.rows()], vec![f64::NAN; first.rows()]];
        Ok(Self {
            held: [second, first],
            own,
            settings,
        })
    }
}

/// The held-out test's checks of its settings and halves: a finite tolerance >= 0, at least
/// two rows a half.
fn check_folds(settings: &HeldOutSettings, held: [&Dataset; 2]) -> Result<()> {
    let tolerance = settings.tolerance;
    if !(tolerance >= 0.0 && tolerance.is_finite()) {
        return Err(Error::config(
            "held-out test",
            format!("the tolerance must be finite and >= 0, got {tolerance}"),
        ));
    }
    if held.iter().any(|half| half.rows() < 2) {
        return Err(Error::config(
            "held-out test",
            "an episode needs at least 4 transitions",
        ));
    }
    Ok(())
}

impl HeldOutFolds {
    /// Every row of the episode, in its order (the first half, then the second), with its
    /// log-density under the half-model that did not see it: what [`absorb_test`] compares a
    /// block with when the episode is tested again later.
    pub fn reference(&self) -> Vec<f64> {
        let mut out = self.own[1].clone();
        out.extend_from_slice(&self.own[0]);
        out
    }

    /// The same folds with a reference on the block's network ([`HeldOutReference::BlockFeatures`]
    /// or [`HeldOutReference::BlockPrior`], `reference`): each held-out half's densities under
    /// `features`' network with a last layer fitted on the other half (and `features`' prior),
    /// or that last layer's prior, in place of the half-models'. `Ok(Err(fault))` when they
    /// are not finite.
    pub fn on_features(
        &self,
        features: &WorldModel,
        reference: HeldOutReference,
    ) -> Result<std::result::Result<Self, String>> {
        let [second, first] = &self.held;
        let dof = self.settings.student_dof;
        Ok(
            cross_densities(features, first, second, dof, reference)?.map(
                |[of_first, of_second]| Self {
                    held: self.held.clone(),
                    own: [of_second, of_first],
                    settings: self.settings,
                },
            ),
        )
    }
}

/// Per row of the episodes in `data` (their lengths in rows, in order, in `episodes`), its
/// log-density under `features`' network with a Bayesian last layer fitted on the other half
/// of its episode ([`halves`]), or under that last layer's prior
/// ([`HeldOutReference::BlockPrior`], `reference`): the reference on the block's network for
/// [`absorb_test`]. `Ok(Err(fault))` when a density is not finite.
pub fn reference_on_features(
    features: &WorldModel,
    data: &Dataset,
    episodes: &[usize],
    student_dof: Option<f64>,
    reference: HeldOutReference,
) -> Result<std::result::Result<Vec<f64>, String>> {
    let total: usize = episodes.iter().sum();
    crate::error::check_len("episode lengths (sum)", data.rows(), total)?;
    let ranges = episode_ranges(episodes);
    // Two Bayesian last layers per episode, each its own evidence search: the episodes on the
    // cores at once (each fit is sequential and deterministic, so the densities do not depend
    // on the threads).
    let per_episode = |rows: &std::ops::Range<usize>| {
        let [first, second] = halves(&data.slice_rows(rows.clone())?)?;
        cross_densities(features, &first, &second, student_dof, reference)
    };
    let mut out = Vec::with_capacity(data.rows());
    for densities in parallel_map(&ranges, per_episode, "the block-features reference")? {
        match densities? {
            Ok([a, b]) => {
                out.extend(a);
                out.extend(b);
            }
            Err(fault) => return Ok(Err(fault)),
        }
    }
    Ok(Ok(out))
}

/// The rows of each episode of a block's data, from the episodes' lengths in order.
pub(super) fn episode_ranges(lengths: &[usize]) -> Vec<std::ops::Range<usize>> {
    let mut start = 0;
    lengths
        .iter()
        .map(|&n| {
            start += n;
            start - n..start
        })
        .collect()
}

/// `f` of every item, in order, computed on up to as many scoped threads as the machine has
/// cores (contiguous chunks of the items); `what` names the work if a thread panics.
pub(super) fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    f: impl Fn(&T) -> R + Sync,
    what: &str,
) -> Result<Vec<R>> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    if threads < 2 || items.len() < 2 {
        return Ok(items.iter().map(&f).collect());
    }
    let chunk = items.len().div_ceil(threads);
    let f = &f;
    std::thread::scope(|scope| {
        let mut chunks = items.chunks(chunk);
        let first = chunks.next().unwrap_or_default();
        let handles: Vec<_> = chunks
            .map(|c| scope.spawn(move || c.iter().map(f).collect::<Vec<R>>()))
            .collect();
        let mut out: Vec<R> = first.iter().map(f).collect();
        for h in handles {
            out.extend(
                h.join()
                    .map_err(|_| Error::WorkerPanicked { what: what.into() })?,
            );
        }
        Ok(out)
    })
}

/// `first`'s per-row log-densities under `features`' network with a last layer fitted on
/// `second`, and `second`'s with one fitted on `first` (with [`HeldOutReference::BlockPrior`]
/// under that last layer's prior); `Ok(Err(fault))` on a numerical fault (a non-finite value,
/// a matrix that does not factor: [`Error::is_numerical`]).
fn cross_densities(
    features: &WorldModel,
    first: &Dataset,
    second: &Dataset,
    student_dof: Option<f64>,
    reference: HeldOutReference,
) -> Result<std::result::Result<[Vec<f64>; 2], String>> {
    let densities = |given: &Dataset, held: &Dataset| -> Result<Vec<f64>> {
        let mut model =
            WorldModel::from_network(features.network().clone(), given, features.blr_config())?;
        if reference == HeldOutReference::BlockPrior {
            // The fit's evidence search chose the prior's alpha and V0; its posterior goes.
            model = model.with_prior_last_layer()?;
        }
        model.row_log_likelihoods(held.inputs(), held.targets(), student_dof)
    };
    let both =
        || -> Result<[Vec<f64>; 2]> { Ok([densities(second, first)?, densities(first, second)?]) };
    match both() {
        Ok(v) => Ok(Ok(v)),
        Err(e) if e.is_numerical() => Ok(Err(format!(
            "the block's network with a last layer on half the episode fails: {e}"
        ))),
        Err(e) => Err(e),
    }
}

/// The first `n / 2` rows of `data` and the rest.
pub fn halves(data: &Dataset) -> Result<[Dataset; 2]> {
    let (n, h) = (data.rows(), data.rows() / 2);
    Ok([data.slice_rows(0..h)?, data.slice_rows(h..n)?])
}

/// Vuong's statistic of the per-row log-density differences `d` shifted by `tolerance`,
/// `z = sqrt(n) (mean(d) + tolerance) / sd(d)`, and its lower-tail p-value.
fn vuong(d: &[f64], tolerance: f64) -> Result<(f64, f64)> {
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let var = d.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    if !(mean.is_finite() && var.is_finite()) {
        return Err(Error::non_finite("held-out log-likelihood ratio"));
    }
    let shifted = mean + tolerance;
    if var == 0.0 {
        return Ok((0.0, if shifted >= 0.0 { 1.0 } else { 0.0 }));
    }
    let z = n.sqrt() * shifted / var.sqrt();
    let normal =
        Normal::new(0.0, 1.0).map_err(|e| Error::config("held-out test", e.to_string()))?;
    Ok((z, normal.cdf(z)))
}

/// [`MergeTest::HeldOut`] against one block: `stat_*` is Vuong's z of each fold, `dof_*` its
/// held-out rows.
///
/// With a tolerance delta > 0 the null hypothesis is that the block predicts the held-out half
/// at most delta nats per transition worse than its reference on the other half
/// ([`HeldOutReference`]; `E[d] >= -delta`), so `z = sqrt(n) (mean(d) + delta) / sd(d)`: an
/// equivalence margin.
/// Without one (delta = 0) any significant shortfall rejects, and the shortfall of a block of
/// the *same* dynamics away from its data is significant: its models are more confident there
/// than right (see [`crate::memory::MemoryConfig::held_out_tolerance`] for what was measured).
///
/// With `start_rows` k > 0, [`ChiSquareTest::start_effect`] is the mean difference over the
/// episode's first k transitions (held out in the backward fold): where every episode begins,
/// so where every block has data of its own.
///
/// The block's densities are its [`Predictive`]'s (one model's Bayesian predictive, or an
/// ensemble block's moment-matched Gaussian); the episode's half-models are always single
/// Bayesian models.
pub fn held_out_test(
    folds: &HeldOutFolds,
    block_id: usize,
    block: &Predictive<'_>,
) -> Result<ChiSquareTest> {
    let settings = folds.settings;
    let mut d: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    let mut density = Vec::new();
    for ((d, held), own) in d.iter_mut().zip(&folds.held).zip(&folds.own) {
        let theirs = match block_densities(block, held, settings)? {
            Ok(v) => v,
            Err(fault) => return Ok(ChiSquareTest::untestable(block_id, fault)),
        };
        *d = theirs.iter().zip(own).map(|(a, b)| a - b).collect();
        if let Some(fault) = non_finite_row(&theirs, own) {
            return Ok(ChiSquareTest::untestable(block_id, fault));
        }
        density.extend(theirs);
    }
    let start_effect = (settings.start_rows > 0).then(|| {
        let start = &d[1][..settings.start_rows.min(d[1].len())];
        start.iter().sum::<f64>() / start.len() as f64
    });
    Ok(ChiSquareTest {
        log_density: Some(mean(&density)),
        log_bayes_factor: None,
        alternative: None,
        per_output: None,
        ..from_differences(block_id, &d, settings.tolerance, start_effect)?
    })
}

/// The mean of `v` (NaN when empty).
fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// [`MergeTest::HeldOut`] of a block's episodes, as candidates again, against another block
/// `block_id`: `data` holds the episodes (their lengths in rows, in order, in `episodes`) and
/// `reference` every row's log-density under its episode's half-model that did not see it
/// ([`HeldOutFolds::reference`], kept from the episode's own test). The forward fold pools
/// the episodes' second halves, the backward fold their first halves; there is no start
/// check. The episodes' half-models are those of their first test, so a later test costs no
/// training: the block predicts the rows again as it is now. Also the p-value of both folds'
/// rows pooled (Vuong's, as for one fold; 0 when the block is untestable).
pub fn absorb_test(
    block_id: usize,
    block: &Predictive<'_>,
    data: &Dataset,
    reference: &[f64],
    episodes: &[usize],
    settings: HeldOutSettings,
) -> Result<(ChiSquareTest, f64)> {
    crate::error::check_len("reference log-densities", data.rows(), reference.len())?;
    let total: usize = episodes.iter().sum();
    crate::error::check_len("episode lengths (sum)", data.rows(), total)?;
    let theirs = match block_densities(block, data, settings)? {
        Ok(v) => v,
        Err(fault) => return Ok((ChiSquareTest::untestable(block_id, fault), 0.0)),
    };
    if let Some(fault) = non_finite_row(&theirs, reference) {
        return Ok((ChiSquareTest::untestable(block_id, fault), 0.0));
    }
    // Per fold (the second halves, then the first) the differences and the block's densities.
    let (mut d, mut density): ([Vec<f64>; 2], [Vec<f64>; 2]) = Default::default();
    let mut start = 0;
    for &n in episodes {
        let half = start + n / 2;
        for i in start..start + n {
            let fold = usize::from(i < half);
            d[fold].push(theirs[i] - reference[i]);
            density[fold].push(theirs[i]);
        }
        start += n;
    }
    if d.iter().any(|f| f.len() < 2) {
        return Err(Error::config(
            "held-out test",
            "an episode needs at least 4 transitions",
        ));
    }
    let pooled: Vec<f64> = d.concat();
    let (_, p) = vuong(&pooled, settings.tolerance)?;
    let t = ChiSquareTest {
        log_density: Some(mean(&density.concat())),
        log_bayes_factor: None,
        alternative: None,
        per_output: None,
        ..from_differences(block_id, &d, settings.tolerance, None)?
    };
    Ok((t, p))
}

/// `block`'s per-row log-densities of `held`, or why they cannot be had (`Ok(Err(fault))`: a
/// non-finite value, the block is untestable there).
fn block_densities(
    block: &Predictive<'_>,
    held: &Dataset,
    settings: HeldOutSettings,
) -> Result<std::result::Result<Vec<f64>, String>> {
    match block.row_log_likelihoods(held.inputs(), held.targets(), settings.student_dof) {
        Ok(v) => Ok(Ok(v)),
        Err(Error::NonFinite { what }) => Ok(Err(format!(
            "non-finite value in its {what} on the held-out half"
        ))),
        Err(e) => Err(e),
    }
}

/// Why the per-row log-densities `theirs` (the block's) and `own` (the episode's half-models')
/// cannot be compared, when a row of either is not finite.
fn non_finite_row(theirs: &[f64], own: &[f64]) -> Option<String> {
    let i = theirs
        .iter()
        .zip(own)
        .position(|(a, b)| !(a - b).is_finite())?;
    Some(format!(
        "the log-densities of held-out row {i} are not both finite (the block's {}, the \
         episode's half-model's {})",
        theirs[i], own[i]
    ))
}

/// The held-out test's record from the per-row log-density differences of its two folds
/// (forward, backward).
fn from_differences(
    block_id: usize,
    d: &[Vec<f64>; 2],
    tolerance: f64,
    start_effect: Option<f64>,
) -> Result<ChiSquareTest> {
    let mut out = [(0.0, 0, 0.0, 0.0); 2];
    for (o, d) in out.iter_mut().zip(d) {
        let (z, p) = vuong(d, tolerance)?;
        *o = (z, d.len(), p, mean(d));
    }
    Ok(ChiSquareTest {
        block: block_id,
        stat_forward: out[0].0,
        dof_forward: out[0].1,
        p_forward: out[0].2,
        stat_backward: out[1].0,
        dof_backward: out[1].1,
        p_backward: out[1].2,
        effect: 0.5 * (out[0].3 + out[1].3),
        start_effect,
        log_density: None,
        log_bayes_factor: None,
        alternative: None,
        per_output: None,
        fault: None,
    })
}

/// One direction: the Mahalanobis statistic of `other`'s mean predictions at `data`'s inputs
/// under `model`'s joint predictive there, and its degrees of freedom (0: no rows compared).
fn one_way(
    model: &WorldModel,
    data: &Dataset,
    other: &WorldModel,
    other_data: &Dataset,
    test: MergeTest,
) -> Result<(f64, usize)> {
    let supported;
    let x = match test {
        MergeTest::Supported => {
            supported = supported_inputs(data, other, other_data)?;
            if supported.is_empty() {
                return Ok((0.0, 0));
            }
            &supported
        }
        MergeTest::Literal | MergeTest::BothEpistemic => data.inputs(),
        MergeTest::HeldOut | MergeTest::GpBayesFactor => {
            return Err(Error::config(
                "merge test",
                format!(
                    "{} does not compare two models' means (see held_out_test and \
                     log_bayes_factor)",
                    test.name()
                ),
            ));
        }
    };
    let own = model.predict_mean(x)?;
    let theirs = other.predict_mean(x)?;
    let r: Vec<f64> = theirs.iter().zip(&own).map(|(a, b)| a - b).collect();
    let stat = match test {
        MergeTest::Literal => model.mahalanobis(x, &r)?,
        MergeTest::BothEpistemic
        | MergeTest::Supported
        | MergeTest::HeldOut
        | MergeTest::GpBayesFactor => {
            let (phi_own, noise_precision) = model.features_and_noise_precision(x)?;
            let (phi_other, _) = other.features_and_noise_precision(x)?;
            let (own_scale, other_scale) = (model.epistemic_scale(), other.epistemic_scale());
            let terms = [
                EpistemicTerm {
                    posterior: model.posterior(),
                    phi: &phi_own,
                    scale: &own_scale,
                },
                EpistemicTerm {
                    posterior: other.posterior(),
                    phi: &phi_other,
                    scale: &other_scale,
                },
            ];
            mahalanobis_low_rank(&noise_precision, &r, &terms)?
        }
    };
    Ok((stat, r.len()))
}

/// Runs both directions of the test of `candidate` (trained on `candidate_data`) against block
/// `block_id`'s model (trained on `block_data`).
pub fn chi_square_test(
    candidate: &WorldModel,
    candidate_data: &Dataset,
    block_id: usize,
    block: &WorldModel,
    block_data: &Dataset,
    test: MergeTest,
) -> Result<ChiSquareTest> {
    let (stat_forward, dof_forward) = one_way(block, block_data, candidate, candidate_data, test)?;
    let (stat_backward, dof_backward) =
        one_way(candidate, candidate_data, block, block_data, test)?;
    let p = |stat, dof| {
        if dof == 0 {
            Ok(0.0)
        } else {
            chi2_sf(stat, dof)
        }
    };
    let ratio = |stat: f64, dof: usize| stat / dof.max(1) as f64;
    Ok(ChiSquareTest {
        block: block_id,
        p_forward: p(stat_forward, dof_forward)?,
        p_backward: p(stat_backward, dof_backward)?,
        effect: -ratio(stat_forward, dof_forward).max(ratio(stat_backward, dof_backward)),
        start_effect: None,
        log_density: None,
        log_bayes_factor: None,
        alternative: None,
        per_output: None,
        fault: None,
        stat_forward,
        dof_forward,
        stat_backward,
        dof_backward,
    })
}
