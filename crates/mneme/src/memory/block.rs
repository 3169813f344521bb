//! Memory blocks and the memory that holds them: insertion, merging and the end-of-episode
//! decision.

use serde::{Deserialize, Serialize};

use super::WindowLikelihood;
use super::merge::{
    ChiSquareTest, HeldOutFolds, HeldOutReference, HeldOutSettings, MergeTest, absorb_test,
    chi_square_test, episode_ranges, held_out_test, reference_on_features,
};
use super::same_function::{SameFunctionSettings, log_bayes_factor};
use crate::model::blr::BlrConfig;
use crate::model::{CrossFit, Dataset, ModelConfig, Predictive, WorldModel, member_seed};
use crate::{Error, Result};

/// Settings of memory development.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MemoryConfig {
    /// Window length W: transitions of the current episode scored each step (>= 1). The
    /// default, 100, is the whole 1 s episode: a block that explained the episode's start well
    /// keeps its lead through a region where every block's model is poor, where a short window
    /// hands over to whichever block is least wrong for a few steps (and a switch of dynamics
    /// within an episode would take longer to detect). docs/EXPERIMENTS.md, "Window length".
    pub window: usize,
    /// Transitions needed in the window before selection may leave the last-used block.
    pub min_window: usize,
    /// The covariance the window's likelihood uses: `joint` (the method, default) or an
    /// ablation (`independent`, `aleatoric_only`, `epistemic_only`; see [`WindowLikelihood`]).
    pub window_likelihood: WindowLikelihood,
    /// How the block that drives is chosen and the episode's block decided (see
    /// [`ChangeDetection`]); `window`, the method, by default.
    pub change_detection: ChangeDetection,
    /// A candidate merges into a block when both chi^2 p-values exceed this (the chi^2 tests;
    /// also CUSUM's alpha, see [`ChangeDetection::Cusum`]); in (0, 1), default 0.05.
    pub p_value_threshold: f64,
    /// The held-out test's threshold on each fold's p-value `Phi(z)` (and consolidation's on
    /// the pooled one), in (0, 1); default 0.05. At 0.5 a block passes a fold when it
    /// predicts the held-out half at least as well on average as the model of the episode's
    /// other half does (z >= 0 with no tolerance: a cross-validated choice between the two,
    /// no significance level); at 0.05 only a significant shortfall rejects.
    pub held_out_threshold: f64,
    /// Which test decides a merge (see [`MergeTest`]): `gp_bayes_factor` by default; the
    /// `held_out_*` settings, `consolidate` and `choose_block = "likelihood"` belong to
    /// `held_out`.
    pub merge_test: MergeTest,
    /// Settings of the Gaussian-process Bayes factor (`merge_test = "gp_bayes_factor"`):
    /// `[memory.same_function]`, see [`SameFunctionSettings`].
    pub same_function: SameFunctionSettings,
    /// What the held-out test compares a block with (see [`HeldOutReference`]): the
    /// episode's own half-models (`halves`, the default) or the block's own network with a
    /// last layer fitted on the other half (`block_features`; needs `merge_test =
    /// "held_out"` and `ensemble = 1`). With shared features a block of one episode of other
    /// dynamics predicts an episode better than its half-models do (their networks learnt on
    /// half an episode): `block_features` leaves the block only the advantage of its last
    /// layer's rows (docs/EXPERIMENTS.md, "The reference on the block's features").
    /// `block_prior` (the same needs) compares with the block's network and that last
    /// layer's prior, which has seen nothing of the episode.
    pub held_out_reference: HeldOutReference,
    /// Degrees of freedom nu (> 0) of the per-row predictive the held-out test compares: unset
    /// (the default) is the Gaussian, a nu the Student t (robust to rows where a model is far
    /// more confident than right). Not the default: docs/EXPERIMENTS.md, "Student-t rows".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held_out_dof: Option<f64>,
    /// The held-out test's tolerance delta, nats per transition: a block passes a fold unless
    /// it predicts the held-out half significantly more than delta nats per transition worse
    /// than the model of the other half (0: any significant shortfall rejects). Among passing
    /// blocks the one with the largest mean difference is chosen. The scale depends on how
    /// predictable the dynamics are: the default, 125, was chosen on seeds 0-9 of the default
    /// arm experiment (docs/EXPERIMENTS.md, "The held-out tolerance and the start check"),
    /// and issue 14 replaces it by a test with no such constant.
    pub held_out_tolerance: f64,
    /// The held-out test's start check: the episode's first this many transitions (where every
    /// episode begins from the arm's reset state, so where every block has data of its own)
    /// must not fall short by more than the tolerance either (0: no check; default 5). A block
    /// that explains the start at least as well as the episode's own model passes on that
    /// alone (see [`super::ChiSquareTest::passes`]). Tied to the arm's reset state; chosen on
    /// seeds 0-9 of the default experiment (docs/EXPERIMENTS.md, "The held-out tolerance and
    /// the start check").
    pub held_out_start_rows: usize,
    /// Most episodes a merged block's feature network is retrained on (>= 1; default 20, the
    /// paper's whole schedule, so its runs retrain on everything). A block with more episodes
    /// retrains its network on this many spread evenly over its history, the newest always
    /// among them, then fits its Bayesian last layer exactly on all the transitions it keeps
    /// (see `keep_episodes`): the training cost of a merge stops growing with the block's data
    /// (a fit of 28 800 rows took 66 times as long as one of 300 here; docs/EXPERIMENTS.md,
    /// "Long runs").
    pub refit_episodes: usize,
    /// Most episodes whose transitions a block keeps (>= 1; default 50). A merge that takes a
    /// block past it drops the transitions of the episodes it took in first (its history
    /// marks them `forgotten`): what a block holds, and with it the resident memory and the
    /// last layer's refit, stops growing with the run. A count of episodes, not tuned: 50
    /// episodes of the arm are 5000 transitions, 720 KB a block, and more than any block of
    /// the paper's schedule or of a random 30-episode one holds, so their runs keep every
    /// transition; the 500-episode run that measures it is in docs/EXPERIMENTS.md ("A block
    /// that keeps its newest episodes").
    pub keep_episodes: usize,
    /// Networks per block, N >= 1. 1 (the default) is the method: one world model whose
    /// Bayesian last layer gives the window likelihood, the merge test's densities and the
    /// rollouts' weight samples. N > 1 makes every block a PETS-style probabilistic ensemble
    /// (the `ensemble_memory` baseline): N world models trained on the block's data with seeds
    /// derived from the training seed ([`crate::model::member_seed`]), each used without its
    /// epistemic term; the window likelihood and the merge test's densities are the members'
    /// moment-matched Gaussian ([`super::EnsembleWindow`], [`crate::model::Predictive`]) and
    /// each rollout particle follows one member ([`crate::plan::EnsembleDynamics`]). N > 1
    /// needs `window_likelihood = "joint"`, `change_detection = "window"` and
    /// `merge_test = "held_out"`.
    pub ensemble: usize,
    /// One feature network for all blocks (`true`) instead of one per block (`false`, the
    /// default). After every episode's decision one network is trained on every block's
    /// transitions (each block's episodes chosen as for a merge, see `refit_episodes`), each
    /// row's input extended by its block's one-hot code; every block's network is then that
    /// network with its code held fixed ([`crate::model::Network::with_inputs_fixed`]) and its
    /// Bayesian last layer is refitted on all of its transitions. A young block so borrows
    /// features learnt on the others' data: on the arm's long run a block of 10 episodes
    /// covers 0.90-0.96 of its later transitions uncalibrated in 3 of 4 environments against
    /// 0.25-0.57 with its own features (docs/EXPERIMENTS.md, "A young block on features shared
    /// with the others"). Not the default: not yet measured in the experiment. Costs one
    /// training on all blocks' data per episode. Needs `ensemble = 1` and
    /// `model.calibration = "none"`.
    pub shared_features: bool,
    /// Whether decisions are revisited (`true`) as the memory grows (default `false`). After
    /// every decision of the merge test, each block's episodes (at most `refit_episodes` of
    /// them) are tested again, as one candidate, against the other blocks (the held-out test's
    /// folds, the episodes' own half-models those of their first test: no training, see
    /// [`super::absorb_test`]; with `held_out_reference = "block_features"` a last layer on
    /// the other block's network per half, [`super::reference_on_features`]); a block that
    /// passes a larger block on both halves pooled joins the largest it passes, until no block
    /// does (with `block_features`, a block of as many episodes only if each explains the
    /// other). A block that a young memory's test could
    /// not yet place with its own dynamics so joins them once the memory knows better. A
    /// candidate that passes several blocks joins the one with the most episodes (a pass
    /// against a larger block is the more powerful test), then the one that explains it best
    /// (with `choose_block = "likelihood"`: the one that explains it best, see
    /// [`BlockChoice`]; with `absorb_equal = false` only into a block of more episodes).
    /// Needs `merge_test = "held_out"`.
    pub consolidate: bool,
    /// How a candidate that passes several blocks chooses among them, at a decision and in
    /// consolidation (see [`BlockChoice`]; default `ranking`).
    pub choose_block: BlockChoice,
    /// Whether consolidation may absorb a block into one of as many episodes, the older
    /// (`true`, the default), or only into one of more (`false`). Two blocks of one episode
    /// each are two single episodes: the held-out statistics of a one-episode block do not
    /// tell its dynamics from another's (docs/EXPERIMENTS.md, "The block's own episodes as
    /// the held-out test's reference"), so with `false` such a pair waits until a third
    /// episode has joined one of them.
    pub absorb_equal: bool,
    /// Whether consolidation tests a pair of blocks again when neither has gained an episode
    /// since their last test (`true`, the default: every pair after every decision), or only
    /// pairs one of which gained data at this episode's end, by the decision or by an
    /// absorption before (`false`). A pair's retest against the memory's networks as they are
    /// now, retrained on other blocks' data (with shared features every block's), asks the
    /// same question of the same episodes again: a pair that fails it after decision after
    /// decision passes by chance in the end (docs/EXPERIMENTS.md, "The block-prior test's
    /// merges across environments, row by row").
    pub retest_unchanged: bool,
    /// Whether consolidation absorbs a block only when each fold passes (`true`: the second
    /// halves of its episodes and their first halves, each above the threshold, as a
    /// decision asks of a candidate's two halves), or when both folds pooled pass (`false`,
    /// the default). The pooled p-value passes a block whose one fold it predicts far better
    /// than its reference and whose other far worse: every absorption across environments
    /// of the block-prior test on new evidence, over 50 runs, was such a pass
    /// (docs/EXPERIMENTS.md, "Consolidation by both folds").
    pub absorb_folds: bool,
    /// Whether a block's Bayesian last layer counts its rows at a power of one over its
    /// episodes (`true`) or as they are (`false`, the default): a block of E episodes is fitted
    /// with likelihood power `model.blr.likelihood_power / E`, so a block of one episode keeps
    /// its exact posterior and a block of E has the data term of its episodes' average; its
    /// predictive stops narrowing as episodes join it. Applies to every fit of a block's last
    /// layer (a merge's retraining, the shared features' refit) and so to the merge test's
    /// references on the block's network, which take the block's power
    /// ([`crate::model::WorldModel::blr_config`]); the rows a posterior is conditioned on within
    /// an episode are not tempered. A count, no constant. Not the default: on seeds its form
    /// was not read from it merged across environments, and on Reacher more than the
    /// untempered test (docs/EXPERIMENTS.md, "The power of one over the block's episodes,
    /// built").
    pub power_per_episode: bool,
    /// Architecture and training of candidates and of merged blocks' retraining.
    pub model: ModelConfig,
}

/// Which of several blocks that pass the merge test a candidate joins
/// ([`MemoryConfig::choose_block`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BlockChoice {
    /// The test's own ranking ([`ChiSquareTest::compare`]); with `consolidate`, the block with
    /// the most episodes first (a pass against a larger block is the more powerful test).
    #[default]
    Ranking,
    /// The block whose predictive gives the candidate's held-out rows the highest mean
    /// log-density ([`ChiSquareTest::log_density`]): the block that explains them best, the
    /// criterion of the per-step selection, whatever each block's reference. Needs
    /// `merge_test = "held_out"`.
    Likelihood,
}

impl BlockChoice {
    /// The config's name of the option.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ranking => "ranking",
            Self::Likelihood => "likelihood",
        }
    }
}

/// How the memory tells which dynamics it is in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChangeDetection {
    /// The method: every step the block with the highest window likelihood drives, and at the
    /// episode's end the merge test decides.
    #[default]
    Window,
    /// A baseline after MBCD (Alegre et al. 2021): CUSUM on one-step log-likelihood ratios
    /// against the active hypothesis, the blocks and new dynamics, with the threshold
    /// -ln(`p_value_threshold`); the hypothesis active at the episode's end decides (the merge
    /// tests are still run and recorded). See the `memory::cusum` module.
    Cusum,
}

impl Default for MemoryConfig {
    fn default() -> Self {
        Self {
            window: 100,
            min_window: 1,
            window_likelihood: WindowLikelihood::Joint,
            change_detection: ChangeDetection::Window,
            p_value_threshold: 0.05,
            held_out_threshold: 0.05,
            merge_test: MergeTest::default(),
            same_function: SameFunctionSettings::default(),
            held_out_reference: HeldOutReference::default(),
            held_out_dof: None,
            held_out_tolerance: 125.0,
            held_out_start_rows: 5,
            refit_episodes: 20,
            keep_episodes: 50,
            ensemble: 1,
            shared_features: false,
            consolidate: false,
            choose_block: BlockChoice::default(),
            absorb_equal: true,
            retest_unchanged: true,
            absorb_folds: false,
            power_per_episode: false,
            model: ModelConfig::default(),
        }
    }
}

impl MemoryConfig {
    /// The last layer's settings for a block of `episodes` (>= 1) episodes: the model's, with
    /// its likelihood power divided by `episodes` under [`MemoryConfig::power_per_episode`].
    pub fn last_layer(&self, episodes: usize) -> BlrConfig {
        let mut blr = self.model.blr.clone();
        if self.power_per_episode {
            blr.likelihood_power /= episodes.max(1) as f64;
        }
        blr
    }

    /// The p-value threshold of the configured merge test: `held_out_threshold` for the
    /// held-out test, `p_value_threshold` for the chi^2 tests, and for the Gaussian-process
    /// Bayes factor 0.5 on one function's posterior probability (prior odds one: the more
    /// probable hypothesis decides).
    pub fn threshold(&self) -> f64 {
        match self.merge_test {
            MergeTest::HeldOut => self.held_out_threshold,
            MergeTest::GpBayesFactor => 0.5,
            _ => self.p_value_threshold,
        }
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        if self.window == 0 {
            return Err(Error::config("memory.window", "must be at least 1"));
        }
        if self.min_window == 0 || self.min_window > self.window {
            return Err(Error::config(
                "memory.min_window",
                format!(
                    "must be in 1..=window ({}), got {}",
                    self.window, self.min_window
                ),
            ));
        }
        if let Some(nu) = self.held_out_dof {
            if !(nu > 0.0 && nu.is_finite()) {
                return Err(Error::config(
                    "memory.held_out_dof",
                    format!("must be finite and > 0 (unset: Gaussian), got {nu}"),
                ));
            }
        }
        let tol = self.held_out_tolerance;
        if !(tol >= 0.0 && tol.is_finite()) {
            return Err(Error::config(
                "memory.held_out_tolerance",
                format!("must be finite and >= 0 (nats per transition), got {tol}"),
            ));
        }
        if self.refit_episodes == 0 {
            return Err(Error::config(
                "memory.refit_episodes",
                "must be at least 1 (episodes a merged block's network is retrained on)",
            ));
        }
        if self.keep_episodes == 0 {
            return Err(Error::config(
                "memory.keep_episodes",
                "must be at least 1 (episodes whose transitions a block keeps)",
            ));
        }
        for (field, t) in [
            ("memory.p_value_threshold", self.p_value_threshold),
            ("memory.held_out_threshold", self.held_out_threshold),
        ] {
            if !(t > 0.0 && t < 1.0) {
                return Err(Error::config(field, format!("must be in (0, 1), got {t}")));
            }
        }
        self.same_function.validate()?;
        self.validate_ensemble()?;
        if self.shared_features && self.ensemble > 1 {
            return Err(Error::config(
                "memory.shared_features",
                "shared features give every block one network and its last layer; an ensemble \
                 memory (memory.ensemble > 1) has several networks per block",
            ));
        }
        if self.shared_features && self.model.calibration != crate::model::Calibration::None {
            return Err(Error::config(
                "memory.shared_features",
                "a shared network's blocks are not calibrated by a cross-fit yet: set \
                 memory.model.calibration = \"none\"",
            ));
        }
        self.model.validate()
    }

    /// `ensemble` is at least 1, and an ensemble (> 1) runs only with the settings it has a
    /// meaning for.
    fn validate_ensemble(&self) -> Result<()> {
        if self.held_out_reference.on_block_network() {
            if self.merge_test != MergeTest::HeldOut {
                return Err(Error::config(
                    "memory.held_out_reference",
                    format!(
                        "{:?} is the held-out test's reference and needs merge_test = \
                         \"held_out\", got {:?}",
                        self.held_out_reference.name(),
                        self.merge_test.name()
                    ),
                ));
            }
            if self.ensemble > 1 {
                return Err(Error::config(
                    "memory.held_out_reference",
                    "a reference on the block's network (block_features, block_prior) fits a \
                     last layer on it; an ensemble memory (memory.ensemble > 1) has several \
                     networks per block",
                ));
            }
        }
        if self.consolidate && self.merge_test != MergeTest::HeldOut {
            return Err(Error::config(
                "memory.consolidate",
                format!(
                    "revisits the decisions of the held-out test and needs merge_test = \
                     \"held_out\", got {:?}",
                    self.merge_test.name()
                ),
            ));
        }
        if self.choose_block == BlockChoice::Likelihood && self.merge_test != MergeTest::HeldOut {
            return Err(Error::config(
                "memory.choose_block",
                format!(
                    "{:?} chooses by the held-out test's log-densities and needs merge_test = \
                     \"held_out\", got {:?}",
                    self.choose_block.name(),
                    self.merge_test.name()
                ),
            ));
        }
        let n = self.ensemble;
        if n == 0 {
            return Err(Error::config(
                "memory.ensemble",
                "must be at least 1 (1: one Bayesian model per block, the method)",
            ));
        }
        if n == 1 {
            return Ok(());
        }
        let conflict = if self.window_likelihood != WindowLikelihood::Joint {
            Some(("memory.window_likelihood", "joint"))
        } else if self.change_detection != ChangeDetection::Window {
            Some(("memory.change_detection", "window"))
        } else if !matches!(
            self.merge_test,
            MergeTest::HeldOut | MergeTest::GpBayesFactor
        ) {
            Some(("memory.merge_test", "gp_bayes_factor or held_out"))
        } else {
            None
        };
        match conflict {
            Some((field, needed)) => Err(Error::config(
                field,
                format!(
                    "an ensemble memory (memory.ensemble = {n}) scores with its members' \
                     moment-matched Gaussian and supports only {needed:?} here (the others \
                     are ablations or tests of one model's Bayesian last layer)"
                ),
            )),
            None => Ok(()),
        }
    }
}

/// Something that happened to a block.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlockEvent {
    /// `created` or `merged`.
    pub kind: EventKind,
    /// Episode at whose end it happened.
    pub episode: usize,
    /// Transitions added.
    pub transitions: usize,
    /// Whether the block has since dropped these transitions to stay within
    /// [`MemoryConfig::keep_episodes`] (default `false`; absent from the JSON when `false`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub forgotten: bool,
}

/// Kinds of [`BlockEvent`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// The block was inserted.
    Created,
    /// A candidate was merged into it.
    Merged,
}

/// One memory block: a trained world model (or an ensemble of them) and the transitions it was
/// trained on.
#[derive(Clone, Debug)]
pub struct Block {
    /// Stable id (never reused).
    pub id: usize,
    /// The model; for an ensemble block, its first member.
    pub model: WorldModel,
    /// An ensemble block's other members (`memory.ensemble - 1` models, trained on the same
    /// data with their own seeds); empty for the method's blocks.
    pub members: Vec<WorldModel>,
    /// Its training data: the rows of the episodes it keeps ([`Block::held`], at most
    /// [`MemoryConfig::keep_episodes`]), in order.
    pub data: Dataset,
    /// Creation and merges.
    pub history: Vec<BlockEvent>,
    /// Hold-out NLL per row of its last training (z-scored units; the last training loss when
    /// there was no hold-out set).
    pub train_loss: f64,
    /// Last episode in which it drove at least one step.
    pub last_used_episode: Option<usize>,
    /// Per row of `data`, its log-density under its episode's half-model that did not see it
    /// ([`HeldOutFolds::reference`]): what [`MemoryConfig::consolidate`] tests the block's
    /// episodes with again. NaN where unknown (the episode was not tested that way, or with
    /// `held_out_reference = "block_features"`, whose retests fit their reference anew).
    pub reference: Vec<f64>,
}

impl Block {
    /// The episodes whose transitions `data` holds, in its order (those of `history` not
    /// [`BlockEvent::forgotten`]).
    pub fn held(&self) -> impl Iterator<Item = &BlockEvent> {
        self.history.iter().filter(|e| !e.forgotten)
    }

    /// The lengths in rows of the episodes `data` holds, in its order.
    pub fn held_lengths(&self) -> Vec<usize> {
        held_lengths(&self.history)
    }

    /// Every model of the block: `model`, then the other ensemble members (just `model` for
    /// the method's blocks).
    pub fn ensemble(&self) -> Vec<&WorldModel> {
        std::iter::once(&self.model).chain(&self.members).collect()
    }

    /// The predictive the block scores data with: its model's Bayesian predictive, or its
    /// ensemble's moment-matched Gaussian when it has other members.
    pub fn predictive(&self) -> Predictive<'_> {
        if self.members.is_empty() {
            Predictive::Bayesian(&self.model)
        } else {
            Predictive::Ensemble(self.ensemble())
        }
    }
}

/// A model trained for the memory, with its ensemble's other members.
struct Trained {
    model: WorldModel,
    members: Vec<WorldModel>,
    /// The model's training loss (see [`Block::train_loss`]).
    loss: f64,
    /// The model's cross-fit (`None` without calibration).
    cross: Option<CrossFit>,
}

/// What the end-of-episode update did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// `merged` or `inserted`.
    pub action: DecisionKind,
    /// The block merged into, or the new block.
    pub block: usize,
    /// The test against every block that existed.
    pub tests: Vec<ChiSquareTest>,
    /// Why, in words.
    pub reason: String,
    /// The blocks absorbed into others after the decision, in order
    /// ([`MemoryConfig::consolidate`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub absorbed: Vec<Absorption>,
}

/// One block absorbed into another by [`MemoryConfig::consolidate`]: its data, episodes and
/// references join the other block, whose model is retrained; its id is gone.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Absorption {
    /// The absorbed block.
    pub block: usize,
    /// The block it joined.
    pub into: usize,
    /// Why, in words (the test that decided).
    pub reason: String,
}

/// Kinds of [`Decision`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DecisionKind {
    /// The candidate's data joined an existing block, which was retrained.
    Merged,
    /// The candidate became a new block.
    Inserted,
}

/// The memory M = {M_1..M_K}.
#[derive(Clone, Debug)]
pub struct Memory {
    config: MemoryConfig,
    blocks: Vec<Block>,
    last_used: Option<usize>,
    next_id: usize,
}

/// How the end-of-episode update picks the block a candidate merges into.
#[derive(Clone)]
enum Target {
    /// The block with the best passing chi^2 test, if any.
    ByTest,
    /// The given block, chosen by the caller for the reason given; `None`: insert.
    Chosen(Option<usize>, String),
    /// The given block's data and model are replaced by the episode's (the latest-model
    /// baseline); `None`: insert.
    Replace(Option<usize>),
}

impl Memory {
    /// An empty memory.
    pub fn new(config: MemoryConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            blocks: Vec::new(),
            last_used: None,
            next_id: 0,
        })
    }

    /// Reassembles a memory from loaded parts (see `persist`).
    /// Block `id`, to corrupt in tests of numerical faults.
    #[cfg(test)]
    pub(crate) fn block_mut(&mut self, id: usize) -> Option<&mut Block> {
        self.blocks.iter_mut().find(|b| b.id == id)
    }

    pub(crate) fn from_parts(
        config: MemoryConfig,
        blocks: Vec<Block>,
        last_used: Option<usize>,
        next_id: usize,
    ) -> Self {
        let memory = Self {
            config,
            blocks,
            last_used,
            next_id,
        };
        for b in &memory.blocks {
            memory.prepare_window(b.id);
        }
        memory
    }

    /// The settings.
    pub fn config(&self) -> &MemoryConfig {
        &self.config
    }

    /// The blocks, in creation order.
    pub fn blocks(&self) -> &[Block] {
        &self.blocks
    }

    /// The block with this id.
    pub fn block(&self, id: usize) -> Option<&Block> {
        self.blocks.iter().find(|b| b.id == id)
    }

    /// The block used last (the one to start an episode with).
    pub fn last_used(&self) -> Option<usize> {
        self.last_used
    }

    /// Id the next inserted block gets.
    pub fn next_id(&self) -> usize {
        self.next_id
    }

    /// Every stored episode's transitions, rebuilt from the blocks' data and histories (a
    /// block's data is its held episodes' rows in the order of its events, [`Block::held`]):
    /// `(episode, block id, data)`, in episode order; episodes a block has forgotten are not
    /// among them.
    pub fn episodes(&self) -> Result<Vec<(usize, usize, Dataset)>> {
        let mut out = Vec::new();
        for b in &self.blocks {
            for (e, rows) in b.held().zip(episode_ranges(&b.held_lengths())) {
                if rows.end > b.data.rows() {
                    return Err(Error::config(
                        "memory",
                        format!("block {}'s history holds more rows than its data", b.id),
                    ));
                }
                out.push((e.episode, b.id, b.data.slice_rows(rows)?));
            }
        }
        out.sort_by_key(|e| e.0);
        Ok(out)
    }

    /// Records that block `id` drove a step in `episode`.
    pub fn mark_used(&mut self, id: usize, episode: usize) -> Result<()> {
        let block = self
            .blocks
            .iter_mut()
            .find(|b| b.id == id)
            .ok_or(Error::NoBlock { id })?;
        block.last_used_episode = Some(episode);
        self.last_used = Some(id);
        Ok(())
    }

    /// The model config with training seed `seed`, for a block of `episodes` episodes (its last
    /// layer's settings [`MemoryConfig::last_layer`]).
    fn model_config(&self, seed: u64, episodes: usize) -> ModelConfig {
        let mut config = self.config.model.clone();
        config.train.seed = seed;
        config.blr = self.config.last_layer(episodes);
        config
    }

    /// Trains a calibrated model on `data` (episodes of the given lengths in rows, in order)
    /// with seed `seed`; `members` also trains the ensemble's other members
    /// ([`Memory::train_members`]).
    fn train(
        &self,
        data: &Dataset,
        episodes: &[usize],
        seed: u64,
        members: bool,
    ) -> Result<Trained> {
        let (model, report, cross) =
            WorldModel::fit_calibrated(&self.model_config(seed, episodes.len()), data, episodes)?;
        let loss = block_loss(&report);
        Ok(Trained {
            model,
            members: if members {
                self.train_members(data, episodes, seed)?
            } else {
                Vec::new()
            },
            loss,
            cross,
        })
    }

    /// [`Memory::train`] for a merged block (`episodes`: the lengths of its episodes, in order):
    /// with more than `refit_episodes` episodes, the network (every ensemble member's) is
    /// trained on that many of them ([`refit_subset`]) and the Bayesian last layer then fitted
    /// on all of `data`, at the subset's calibration scale.
    fn train_merged(&self, data: &Dataset, episodes: &[usize], seed: u64) -> Result<Trained> {
        let kept = refit_subset(episodes.len(), self.config.refit_episodes);
        if kept.len() == episodes.len() {
            return self.train(data, episodes, seed, true);
        }
        let parts = episode_rows(data, episodes, &kept)?;
        let subset = Dataset::concat(&parts.iter().collect::<Vec<_>>())?
            .ok_or_else(|| Error::config("memory", "nothing to retrain on"))?;
        let lengths: Vec<usize> = kept.iter().map(|&e| episodes[e]).collect();
        let trained = self.train(&subset, &lengths, seed, true)?;
        let blr = self.config.last_layer(episodes.len());
        let refit = |fitted: &WorldModel| fitted.refit_last_layer(data, &blr);
        Ok(Trained {
            model: refit(&trained.model)?,
            members: trained.members.iter().map(refit).collect::<Result<_>>()?,
            loss: trained.loss,
            cross: None,
        })
    }

    /// The ensemble's members beyond the first (none for the method), trained as
    /// [`Memory::train`] trains the first, each with its own seed ([`member_seed`]).
    fn train_members(
        &self,
        data: &Dataset,
        episodes: &[usize],
        seed: u64,
    ) -> Result<Vec<WorldModel>> {
        (1..self.config.ensemble)
            .map(|k| {
                let config = self.model_config(member_seed(seed, k), episodes.len());
                Ok(WorldModel::fit_calibrated(&config, data, episodes)?.0)
            })
            .collect()
    }

    /// Trains a model (or an ensemble, see [`MemoryConfig::ensemble`]) on `data` (one
    /// episode) and inserts it as a new block; returns its id.
    pub fn insert(&mut self, data: Dataset, episode: usize, seed: u64) -> Result<usize> {
        let mut trained = self.train(&data, &[data.rows()], seed, true)?;
        let folds = if self.config.consolidate && data.rows() >= 4 {
            Some(self.held_out_folds(&data, seed, trained.cross.take())?)
        } else {
            None
        };
        let reference = reference_of(folds.as_ref(), data.rows());
        let id = self.push_block(trained, data, reference, episode);
        self.share_features(seed)?;
        Ok(id)
    }

    /// With [`MemoryConfig::shared_features`]: trains one network with seed `seed` on every
    /// block's transitions (the episodes [`refit_subset`] keeps), each row's input extended by
    /// its block's one-hot code (its position among the blocks), and gives every block that
    /// network with its code held fixed and a Bayesian last layer fitted on all its
    /// transitions. Nothing without it.
    fn share_features(&mut self, seed: u64) -> Result<()> {
        if !self.config.shared_features || self.blocks.is_empty() {
            return Ok(());
        }
        let n = self.blocks.len();
        let mut parts = Vec::new();
        for (k, block) in self.blocks.iter().enumerate() {
            let lengths = block.held_lengths();
            let kept = refit_subset(lengths.len(), self.config.refit_episodes);
            for rows in episode_rows(&block.data, &lengths, &kept)? {
                parts.push(rows.with_one_hot(k, n)?);
            }
        }
        let all = Dataset::concat(&parts.iter().collect::<Vec<_>>())?
            .ok_or_else(|| Error::config("memory", "no transitions to share features on"))?;
        let (net, report) = self.model_config(seed, 1).fit(&all)?;
        let loss = block_loss(&report);
        let dim = net.input_dim() - n;
        for (k, block) in self.blocks.iter_mut().enumerate() {
            let code: Vec<(usize, f64)> = (0..n)
                .map(|j| (dim + j, f64::from(u8::from(j == k))))
                .collect();
            let own = net.with_inputs_fixed(&code)?;
            let blr = self.config.last_layer(block.held().count());
            block.model = WorldModel::from_network(own, &block.data, &blr)?;
            block.train_loss = loss;
        }
        for id in self.blocks.iter().map(|b| b.id).collect::<Vec<_>>() {
            self.prepare_window(id);
        }
        Ok(())
    }

    fn push_block(
        &mut self,
        trained: Trained,
        data: Dataset,
        reference: Vec<f64>,
        episode: usize,
    ) -> usize {
        let id = self.next_id;
        self.next_id += 1;
        self.blocks.push(Block {
            id,
            history: vec![BlockEvent {
                kind: EventKind::Created,
                episode,
                transitions: data.rows(),
                forgotten: false,
            }],
            model: trained.model,
            members: trained.members,
            data,
            train_loss: trained.loss,
            last_used_episode: None,
            reference,
        });
        self.prepare_window(id);
        self.last_used = Some(id);
        id
    }

    /// Forms block `id`'s posterior covariance now when the per-step selection's windows will
    /// need it (joint windows of more than one transition over a method's block: their
    /// covariance form starts from it), so that the first step of the next episode does not
    /// pay its O((d p)^3).
    fn prepare_window(&self, id: usize) {
        let c = &self.config;
        let joint = c.change_detection == ChangeDetection::Window
            && c.window_likelihood == WindowLikelihood::Joint
            && c.window > 1;
        if let Some(block) = self.block(id).filter(|b| joint && b.members.is_empty()) {
            block.model.posterior().shared_covariance();
        }
    }

    /// The end-of-episode update: trains a candidate on the episode's transitions, tests it
    /// both ways against every block, merges it into the block with the largest smaller p-value
    /// when both exceed the threshold (retraining that block on the union), otherwise inserts it.
    pub fn end_episode(&mut self, data: Dataset, episode: usize, seed: u64) -> Result<Decision> {
        self.update(data, episode, seed, Target::ByTest)
    }

    /// The known-environment baseline of [`Memory::end_episode`]: the tests are run and recorded
    /// as usual, but the candidate merges into `same_as` (the block of the episode's true
    /// environment) or, when that is `None`, is inserted. An upper bound for memory development,
    /// for comparison only: it reads a label the agent is never given.
    pub fn end_episode_known(
        &mut self,
        data: Dataset,
        episode: usize,
        seed: u64,
        same_as: Option<usize>,
    ) -> Result<Decision> {
        let reason = match same_as {
            Some(_) => "known environment: its block",
            None => "known environment: not met before",
        };
        self.end_episode_chosen(data, episode, seed, same_as, reason)
    }

    /// The end-of-episode update decided by the caller: the candidate merges into `block` (or
    /// is inserted when `None`), with `reason` recorded; the tests are still run and recorded.
    pub fn end_episode_chosen(
        &mut self,
        data: Dataset,
        episode: usize,
        seed: u64,
        block: Option<usize>,
        reason: impl Into<String>,
    ) -> Result<Decision> {
        self.update(data, episode, seed, Target::Chosen(block, reason.into()))
    }

    /// The latest-model baseline of [`Memory::end_episode`]: the tests are run and recorded as
    /// usual, then block `block`'s data become the episode's alone and its model is refitted on
    /// them (its history restarts at this episode); `None` inserts. For comparison only.
    pub fn end_episode_replacing(
        &mut self,
        data: Dataset,
        episode: usize,
        seed: u64,
        block: Option<usize>,
    ) -> Result<Decision> {
        self.update(data, episode, seed, Target::Replace(block))
    }

    /// [`Memory::end_episode`], [`Memory::end_episode_known`] or
    /// [`Memory::end_episode_replacing`], as `target` says.
    fn update(
        &mut self,
        data: Dataset,
        episode: usize,
        seed: u64,
        target: Target,
    ) -> Result<Decision> {
        if data.rows() == 0 {
            return Err(Error::config(
                "memory",
                "an episode with no transitions cannot be stored",
            ));
        }
        let needed = match self.config.merge_test {
            MergeTest::HeldOut => Some((4, "splits an episode in halves and")),
            MergeTest::GpBayesFactor => Some((2, "fits a Gaussian process and")),
            _ => None,
        };
        if let Some((rows, why)) = needed {
            if !self.blocks.is_empty() && data.rows() < rows {
                return Err(Error::config(
                    "memory.merge_test",
                    format!(
                        "{} {why} needs at least {rows} transitions, got {}",
                        self.config.merge_test.name(),
                        data.rows()
                    ),
                ));
            }
        }
        // The candidate's model, trained when a test first reads it or, if none does (the
        // Gaussian-process factor), when the episode is inserted: the same model either way,
        // since nothing it is trained from changes before then. Its other ensemble members are
        // trained only if it is inserted.
        let mut candidate: Option<Trained> = None;
        let folds = match self.config.merge_test {
            MergeTest::HeldOut
                if !self.blocks.is_empty() || (self.config.consolidate && data.rows() >= 4) =>
            {
                let cross = self.candidate(&mut candidate, &data, seed)?.cross.take();
                Some(self.held_out_folds(&data, seed, cross)?)
            }
            _ => None,
        };
        let reference = reference_of(folds.as_ref(), data.rows());
        let mut tests = Vec::with_capacity(self.blocks.len());
        for b in &self.blocks {
            tests.push(match &folds {
                Some(Ok(folds)) => match self.config.held_out_reference {
                    HeldOutReference::Halves => held_out_test(folds, b.id, &b.predictive())?,
                    r => match folds.on_features(&b.model, r)? {
                        Ok(folds) => held_out_test(&folds, b.id, &b.predictive())?,
                        Err(fault) => ChiSquareTest::untestable(b.id, fault),
                    },
                },
                Some(Err(fault)) => ChiSquareTest::untestable(b.id, fault.clone()),
                None if self.config.merge_test == MergeTest::GpBayesFactor => {
                    match log_bayes_factor(&b.data, &data, &self.config.same_function) {
                        Ok(same) => ChiSquareTest::bayes_factor(
                            b.id,
                            &same,
                            self.config.same_function.alternative,
                        ),
                        Err(e) if e.is_numerical() => {
                            ChiSquareTest::untestable(b.id, e.to_string())
                        }
                        Err(e) => return Err(e),
                    }
                }
                None => chi_square_test(
                    &self.candidate(&mut candidate, &data, seed)?.model,
                    &data,
                    b.id,
                    &b.model,
                    &b.data,
                    self.config.merge_test,
                )?,
            });
        }
        let (threshold, tolerance) = (self.config.threshold(), self.config.held_out_tolerance);
        let test = self.config.merge_test;
        let replace = matches!(target, Target::Replace(_));
        let by_test = matches!(target, Target::ByTest);
        let chosen_reason = match &target {
            Target::Chosen(_, reason) => Some(reason.clone()),
            _ => None,
        };
        let mut reverse: Vec<(usize, f64)> = Vec::new();
        let best = match target {
            Target::Chosen(block, reason) => block.map(|id| (id, reason)),
            Target::Replace(block) => block.map(|id| {
                (
                    id,
                    "latest model: the block is refitted on this episode alone".to_string(),
                )
            }),
            Target::ByTest => {
                // With a reference on the block's network a block of one episode passes only if
                // the candidate's model explains that episode too (the pooled p of it, per
                // block).
                let mut passing: Vec<&ChiSquareTest> = Vec::new();
                for t in tests.iter().filter(|t| t.passes(threshold, tolerance)) {
                    let block = self.block(t.block).ok_or(Error::NoBlock { id: t.block })?;
                    if self.two_way(block, 1) {
                        let model = &self.candidate(&mut candidate, &data, seed)?.model;
                        let p = self.explains(model, &self.retested(block)?)?;
                        reverse.push((t.block, p));
                        if p <= threshold {
                            continue;
                        }
                    }
                    passing.push(t);
                }
                let size = |t: &ChiSquareTest| self.block(t.block).map_or(0, |b| b.history.len());
                passing
                    .iter()
                    .copied()
                    .max_by(|a, b| self.better((a, size(a)), (b, size(b))))
                    .map(|t| {
                        let why = t.verdict(threshold, tolerance).unwrap_or_default();
                        let chosen = if passing.len() > 1 {
                            let largest = if self.by_size() {
                                format!("as the largest ({} episodes), then ", size(t))
                            } else {
                                String::new()
                            };
                            format!(
                                "; chosen among {} passing blocks {largest}{}",
                                passing.len(),
                                self.ranking(t)
                            )
                        } else {
                            String::new()
                        };
                        let back = reverse.iter().find(|(b, _)| *b == t.block).map_or(
                            String::new(),
                            |(_, p)| {
                                format!(
                                    "; its one episode is explained by the candidate's model too \
                                     (p = {p:.3} over both halves)"
                                )
                            },
                        );
                        (
                            t.block,
                            format!("block {} passes: {why}{back}{chosen}", t.block),
                        )
                    })
            }
        };
        let mut decision = match best {
            Some((target, reason)) => {
                let index = self
                    .blocks
                    .iter()
                    .position(|b| b.id == target)
                    .ok_or(Error::NoBlock { id: target })?;
                // The latest-model baseline starts the block afresh from this episode.
                let event = BlockEvent {
                    kind: if replace {
                        EventKind::Created
                    } else {
                        EventKind::Merged
                    },
                    episode,
                    transitions: data.rows(),
                    forgotten: false,
                };
                self.join(index, !replace, &data, vec![event], &reference, seed)?;
                self.last_used = Some(target);
                Decision {
                    action: DecisionKind::Merged,
                    block: target,
                    reason,
                    tests,
                    absorbed: Vec::new(),
                }
            }
            None => {
                let reason = if let Some(reason) = chosen_reason {
                    reason
                } else if replace {
                    "latest model: the first model".to_string()
                } else if tests.is_empty() {
                    "the memory was empty".to_string()
                } else if !reverse.is_empty() {
                    let each: Vec<String> = reverse
                        .iter()
                        .map(|(b, p)| format!("block {b}'s under the candidate's model p = {p:.3}"))
                        .collect();
                    format!(
                        "no block passes the {} test both ways: every block that passes holds one \
                         episode, which the candidate's model does not explain (over both \
                         halves, not above {threshold}: {})",
                        test.name(),
                        each.join(", ")
                    )
                } else {
                    let best = tests
                        .iter()
                        .max_by(|a, b| a.compare(b, test))
                        .map(|t| {
                            format!(
                                "; the best, block {} ({}), fails: {}",
                                t.block,
                                t.ranking(test),
                                t.verdict(threshold, tolerance).err().unwrap_or_default()
                            )
                        })
                        .unwrap_or_default();
                    format!("no block passes the {} test{best}", test.name())
                };
                let mut candidate = self.trained(candidate, &data, seed)?;
                candidate.members = self.train_members(&data, &[data.rows()], seed)?;
                let id = self.push_block(candidate, data, reference, episode);
                self.share_features(seed)?;
                Decision {
                    action: DecisionKind::Inserted,
                    block: id,
                    tests,
                    reason,
                    absorbed: Vec::new(),
                }
            }
        };
        if by_test {
            decision.absorbed = self.consolidate(decision.block, seed)?;
        }
        Ok(decision)
    }

    /// Adds the episodes `events` (their rows `data`, in order, with their `reference`) to
    /// block `index` (`keep` false: in place of its own, the latest-model baseline), drops the
    /// transitions of the episodes it took in first beyond `keep_episodes` ([`forget_first`]),
    /// retrains it (as a merged block; with shared features every block, from the shared
    /// network) and readies its window.
    fn join(
        &mut self,
        index: usize,
        keep: bool,
        data: &Dataset,
        events: Vec<BlockEvent>,
        reference: &[f64],
        seed: u64,
    ) -> Result<()> {
        let block = &self.blocks[index];
        let mut parts: Vec<&Dataset> = if keep { vec![&block.data] } else { Vec::new() };
        parts.push(data);
        let merged =
            Dataset::concat(&parts)?.ok_or_else(|| Error::config("memory", "nothing to merge"))?;
        let (mut history, mut references) = if keep {
            (block.history.clone(), block.reference.clone())
        } else {
            (Vec::new(), Vec::new())
        };
        history.extend(events);
        references.extend_from_slice(reference);
        let (merged, references) =
            forget_first(&mut history, merged, references, self.config.keep_episodes)?;
        let episodes = held_lengths(&history);
        let trained = if self.config.shared_features {
            None
        } else {
            Some(self.train_merged(&merged, &episodes, seed)?)
        };
        let block = &mut self.blocks[index];
        block.history = history;
        block.data = merged;
        block.reference = references;
        if let Some(trained) = trained {
            block.model = trained.model;
            block.members = trained.members;
            block.train_loss = trained.loss;
        }
        let id = block.id;
        self.share_features(seed)?;
        self.prepare_window(id);
        Ok(())
    }

    /// The held-out test's settings.
    fn held_out_settings(&self) -> HeldOutSettings {
        HeldOutSettings {
            student_dof: self.config.held_out_dof,
            tolerance: self.config.held_out_tolerance,
            start_rows: self.config.held_out_start_rows,
        }
    }

    /// The candidate model of [`Memory::update`]: the one in `slot`, or else `data`'s trained
    /// with the episode's `seed`.
    fn trained(&self, slot: Option<Trained>, data: &Dataset, seed: u64) -> Result<Trained> {
        match slot {
            Some(c) => Ok(c),
            None => self.train(data, &[data.rows()], seed, false),
        }
    }

    /// [`Memory::trained`], kept in `slot` for the tests that read it after this one.
    fn candidate<'a>(
        &self,
        slot: &'a mut Option<Trained>,
        data: &Dataset,
        seed: u64,
    ) -> Result<&'a mut Trained> {
        let trained = self.trained(slot.take(), data, seed)?;
        Ok(slot.insert(trained))
    }

    /// The held-out test's folds of episode `data` (`cross`: its cross-fit when training made
    /// one already, else one is trained with seed `seed`); `Err(fault)` when its half-models
    /// cannot score the other half: nothing to test against. With
    /// [`HeldOutReference::BlockFeatures`] the halves alone ([`HeldOutFolds::unreferenced`]: no
    /// half-model is trained, and the episode's kept reference is NaN).
    fn held_out_folds(
        &self,
        data: &Dataset,
        seed: u64,
        cross: Option<CrossFit>,
    ) -> Result<std::result::Result<HeldOutFolds, String>> {
        // With a reference on the block's network the half-models are not part of the test.
        if self.config.held_out_reference.on_block_network() {
            return Ok(Ok(HeldOutFolds::unreferenced(
                data,
                self.held_out_settings(),
            )?));
        }
        // The candidate's cross-fit: the episode's halves, each with the model of the other
        // (calibrated like the candidate).
        let folds = match cross {
            Some(c) => Ok(c),
            None => CrossFit::new(&self.model_config(seed, 1), data, &[data.rows()]),
        }
        .and_then(|cross| {
            let [first, second] = cross.folds;
            HeldOutFolds::new([second, first], self.held_out_settings())
        });
        match folds {
            Ok(folds) => Ok(Ok(folds)),
            Err(Error::NonFinite { what }) => Ok(Err(format!(
                "the episode's half-models give a non-finite value in their {what}"
            ))),
            Err(e) => Err(e),
        }
    }

    /// With [`MemoryConfig::consolidate`]: [`Memory::absorb_one`] until no block is absorbed.
    /// `decided` is the block the decision merged into or inserted: the first block to have
    /// gained data at this episode's end ([`MemoryConfig::retest_unchanged`]).
    fn consolidate(&mut self, decided: usize, seed: u64) -> Result<Vec<Absorption>> {
        let mut out = Vec::new();
        if !self.config.consolidate {
            return Ok(out);
        }
        let mut changed = vec![decided];
        while let Some(a) = self.absorb_one(&changed, seed)? {
            changed.push(a.into);
            out.push(a);
        }
        Ok(out)
    }

    /// Tests every block's episodes again (at most `refit_episodes` of them, [`refit_subset`]),
    /// as one candidate, against every block with more episodes (as many: older;
    /// [`absorb_test`], the reference the episodes' kept half-models' densities or, with
    /// [`HeldOutReference::BlockFeatures`], [`reference_on_features`] on the other block). A
    /// block that passes one on both halves pooled (the p-value over all the rows above the
    /// threshold; with `absorb_folds` each half too; against a block of as many episodes with
    /// a reference on the block's network, also the other way, [`Memory::two_way`]) is
    /// absorbed into the largest it passes (then the one that explains it best; with
    /// [`BlockChoice::Likelihood`] the one that explains it best), which is retrained; of
    /// several such blocks, the one with the largest effect goes first. With `absorb_equal =
    /// false` only blocks of more episodes are tried; with `retest_unchanged = false` only
    /// pairs with a block in `changed`, those that gained data at this episode's end. `None`
    /// when none passes.
    ///
    /// Only the smaller block is tested against the larger: a block of one episode predicts
    /// anything vaguely, as vaguely as an episode's half-models, so the test of a larger
    /// block against it has no power (docs/EXPERIMENTS.md, "Revisiting decisions").
    fn absorb_one(&mut self, changed: &[usize], seed: u64) -> Result<Option<Absorption>> {
        if self.blocks.len() < 2 {
            return Ok(None);
        }
        let settings = self.held_out_settings();
        let threshold = self.config.held_out_threshold;
        let mut best: Option<(usize, usize, ChiSquareTest, Pass)> = None;
        let kind = self.config.held_out_reference;
        let on_features = kind.on_block_network();
        // Every block's retested episodes, sliced once for all pairs.
        let retests: Vec<Retest> = self
            .blocks
            .iter()
            .map(|b| self.retested(b))
            .collect::<Result<_>>()?;
        for ((bi, b), retest) in self.blocks.iter().enumerate().zip(&retests) {
            if !on_features && b.reference.iter().any(|v| !v.is_finite()) {
                continue;
            }
            let Retest {
                data,
                reference,
                lengths,
                ..
            } = retest;
            // The block to join of the larger ones that pass, as [`Memory::better`] orders.
            let size = |b: &Block| (b.history.len(), std::cmp::Reverse(b.id));
            let mut top: Option<(usize, ChiSquareTest, Pass)> = None;
            for (ai, a) in self.blocks.iter().enumerate() {
                let larger = if self.config.absorb_equal {
                    size(a) > size(b)
                } else {
                    a.history.len() > b.history.len()
                };
                let retest = self.config.retest_unchanged
                    || changed.contains(&a.id)
                    || changed.contains(&b.id);
                if !larger || !retest {
                    continue;
                }
                // With a reference on the block's network, on a's network: computed per pair.
                let on_a;
                let reference = if on_features {
                    match reference_on_features(
                        &a.model,
                        data,
                        lengths,
                        settings.student_dof,
                        kind,
                    )? {
                        Ok(r) => on_a = r,
                        Err(_) => continue,
                    }
                    &on_a
                } else {
                    reference
                };
                let (t, pooled) =
                    absorb_test(a.id, &a.predictive(), data, reference, lengths, settings)?;
                let better = |(aj, u, _): &(usize, ChiSquareTest, Pass)| {
                    let theirs = self.blocks[*aj].history.len();
                    self.better((&t, size(a).0), (u, theirs)).is_gt()
                };
                let folds = !self.config.absorb_folds
                    || (t.p_forward > threshold && t.p_backward > threshold);
                if t.fault.is_some()
                    || pooled <= threshold
                    || !folds
                    || !top.as_ref().is_none_or(better)
                {
                    continue;
                }
                // Between blocks of as many episodes, the evidence both ways.
                let back = if self.two_way(a, b.history.len()) {
                    let p = self.explains(&b.model, &retests[ai])?;
                    if p <= threshold {
                        continue;
                    }
                    Some(p)
                } else {
                    None
                };
                top = Some((ai, t, Pass { pooled, back }));
            }
            let Some((ai, t, pass)) = top else { continue };
            if best.as_ref().is_none_or(|(_, _, u, _)| t.effect > u.effect) {
                best = Some((bi, ai, t, pass));
            }
        }
        let Some((bi, ai, t, Pass { pooled, back })) = best else {
            return Ok(None);
        };
        let back = back.map_or(String::new(), |p| {
            format!(
                "; and the other block's episodes are explained by its model (p = {p:.3} over \
                 both halves)"
            )
        });
        let because = format!(
            "its {} episode(s), tested again against the memory as it is now, give p = {pooled:.3} \
             over both halves, above {threshold} (mean {:+.1} nats per transition; the halves' \
             p-values {:.3} (forward) and {:.3} (backward)){back}",
            self.blocks[bi].history.len(),
            t.effect,
            t.p_forward,
            t.p_backward
        );
        let b = self.blocks.remove(bi);
        let ai = if ai > bi { ai - 1 } else { ai };
        let events = b
            .history
            .iter()
            .map(|e| BlockEvent {
                kind: EventKind::Merged,
                ..e.clone()
            })
            .collect();
        let a = &mut self.blocks[ai];
        a.last_used_episode = a.last_used_episode.max(b.last_used_episode);
        let into = a.id;
        if self.last_used == Some(b.id) {
            self.last_used = Some(into);
        }
        self.join(ai, true, &b.data, events, &b.reference, seed)?;
        Ok(Some(Absorption {
            block: b.id,
            into,
            reason: format!("block {} absorbed into block {into}: {because}", b.id),
        }))
    }

    /// Block `b`'s episodes as a retest tests them: at most `refit_episodes` of them, as a
    /// merge retrains on (the cost of a retest stops growing with the block).
    pub(super) fn retested(&self, b: &Block) -> Result<Retest> {
        let lengths = b.held_lengths();
        let kept = refit_subset(lengths.len(), self.config.refit_episodes);
        let ranges = episode_ranges(&lengths);
        let parts = episode_rows(&b.data, &lengths, &kept)?;
        let data = Dataset::concat(&parts.iter().collect::<Vec<_>>())?
            .ok_or_else(|| Error::config("memory", "a block without transitions"))?;
        let reference: Vec<f64> = kept
            .iter()
            .flat_map(|&e| b.reference[ranges[e].clone()].iter().copied())
            .collect();
        let lengths: Vec<usize> = kept.iter().map(|&e| lengths[e]).collect();
        Ok(Retest {
            id: b.id,
            data,
            reference,
            lengths,
        })
    }

    /// Whether blocks that pass are chosen by their held-out log-density
    /// ([`BlockChoice::Likelihood`]).
    fn by_likelihood(&self) -> bool {
        self.config.choose_block == BlockChoice::Likelihood
    }

    /// Whether blocks that pass are chosen by their number of episodes first (with
    /// consolidation, by the ranking: a pass against a larger block is the more powerful test).
    fn by_size(&self) -> bool {
        self.config.consolidate && !self.by_likelihood()
    }

    /// How block test `a` compares with `b` as the block to join, both passing, each with its
    /// block's number of episodes: by the test's ranking ([`ChiSquareTest::compare`]), the
    /// larger block first when [`Memory::by_size`]; or, with [`BlockChoice::Likelihood`], by
    /// the held-out log-density, then the ranking.
    fn better(
        &self,
        (a, a_episodes): (&ChiSquareTest, usize),
        (b, b_episodes): (&ChiSquareTest, usize),
    ) -> std::cmp::Ordering {
        let ranking = a.compare(b, self.config.merge_test);
        if self.by_likelihood() {
            let density = |t: &ChiSquareTest| t.log_density.unwrap_or(f64::NEG_INFINITY);
            return density(a).total_cmp(&density(b)).then(ranking);
        }
        let size = if self.by_size() {
            a_episodes.cmp(&b_episodes)
        } else {
            std::cmp::Ordering::Equal
        };
        size.then(ranking)
    }

    /// What [`Memory::better`] chose a block by, in words.
    fn ranking(&self, t: &ChiSquareTest) -> String {
        match t.log_density {
            Some(l) if self.by_likelihood() => format!(
                "by its mean log-density of the held-out rows, {l:+.1} nats per transition, \
                 the highest"
            ),
            _ => t.ranking(self.config.merge_test),
        }
    }

    /// Whether a pass against `block` by a candidate of `episodes` episodes needs the evidence
    /// the other way too ([`Memory::explains`]): with a reference on the block's network
    /// ([`HeldOutReference::on_block_network`]), when
    /// the block holds no more episodes than the candidate. A block that young predicts
    /// another environment about as vaguely as the reference does, so a pass against it alone
    /// is weak evidence (docs/EXPERIMENTS.md, "The reference on the block's features").
    fn two_way(&self, block: &Block, episodes: usize) -> bool {
        self.config.held_out_reference.on_block_network() && block.history.len() <= episodes
    }

    /// How well `model` explains a block's episodes (`retest`, [`Memory::retested`]): the
    /// pooled p-value of their retest ([`absorb_test`]) against `model`, with the
    /// memory's reference on `model`'s network (0 when a density is not finite).
    pub(super) fn explains(&self, model: &WorldModel, retest: &Retest) -> Result<f64> {
        let settings = self.held_out_settings();
        let Retest {
            id, data, lengths, ..
        } = retest;
        let Ok(reference) = reference_on_features(
            model,
            data,
            lengths,
            settings.student_dof,
            self.config.held_out_reference,
        )?
        else {
            return Ok(0.0);
        };
        let pred = Predictive::Bayesian(model);
        let (t, pooled) = absorb_test(*id, &pred, data, &reference, lengths, settings)?;
        Ok(if t.fault.is_none() { pooled } else { 0.0 })
    }
}

/// A block's episodes as a retest tests them ([`Memory::retested`]): the block's id, their
/// rows, their kept references ([`Block::reference`]) and their lengths in rows.
pub(super) struct Retest {
    id: usize,
    data: Dataset,
    reference: Vec<f64>,
    lengths: Vec<usize>,
}

/// A retest's pass: the pooled p-value, and the other way's where it was needed
/// ([`Memory::two_way`]).
struct Pass {
    pooled: f64,
    back: Option<f64>,
}

/// Per row of an episode of `rows` transitions, its reference log-density from the held-out
/// test's `folds` ([`HeldOutFolds::reference`]); NaN when there are none.
fn reference_of(
    folds: Option<&std::result::Result<HeldOutFolds, String>>,
    rows: usize,
) -> Vec<f64> {
    match folds {
        Some(Ok(folds)) => folds.reference(),
        _ => vec![f64::NAN; rows],
    }
}

/// The training loss recorded for a block (see [`Block::train_loss`]): the best hold-out NLL,
/// else the last epoch's training loss.
fn block_loss(report: &crate::model::TrainReport) -> f64 {
    report
        .best_holdout_nll
        .or(report.history.last().map(|e| e.train_loss))
        .unwrap_or(f64::NAN)
}

/// The rows of episodes `kept` (indices into `lengths`, the episodes' lengths in order) of a
/// block's `data`, one data set each.
fn episode_rows(data: &Dataset, lengths: &[usize], kept: &[usize]) -> Result<Vec<Dataset>> {
    let ranges = episode_ranges(lengths);
    kept.iter()
        .map(|&e| data.slice_rows(ranges[e].clone()))
        .collect()
}

/// The lengths in rows of the episodes of `history` not forgotten, in order: the episodes a
/// block's data holds.
pub(crate) fn held_lengths(history: &[BlockEvent]) -> Vec<usize> {
    history
        .iter()
        .filter(|e| !e.forgotten)
        .map(|e| e.transitions)
        .collect()
}

/// Marks the first episodes of `history` that `data` (their rows, in order) still holds
/// forgotten until it holds at most `keep`, and returns `data` and `reference` (one value per
/// row) without their rows.
fn forget_first(
    history: &mut [BlockEvent],
    data: Dataset,
    reference: Vec<f64>,
    keep: usize,
) -> Result<(Dataset, Vec<f64>)> {
    let held = history.iter().filter(|e| !e.forgotten).count();
    if held <= keep {
        return Ok((data, reference));
    }
    let mut rows = 0;
    for e in history
        .iter_mut()
        .filter(|e| !e.forgotten)
        .take(held - keep)
    {
        e.forgotten = true;
        rows += e.transitions;
    }
    crate::error::check_len("block references", data.rows(), reference.len())?;
    Ok((
        data.slice_rows(rows..data.rows())?,
        reference[rows..].to_vec(),
    ))
}

/// The episodes (0-based, ascending) of a block of `episodes` that its network is retrained
/// on, at most `limit` (>= 1) of them: all when they fit, otherwise `limit` spread evenly from
/// the first to the newest (`limit` 1: the newest alone).
pub(crate) fn refit_subset(episodes: usize, limit: usize) -> Vec<usize> {
    if episodes <= limit {
        return (0..episodes).collect();
    }
    if limit == 1 {
        return vec![episodes - 1];
    }
    // Rounded positions i (n - 1) / (limit - 1): distinct, since the step exceeds 1.
    (0..limit)
        .map(|i| (i * (episodes - 1) + (limit - 1) / 2) / (limit - 1))
        .collect()
}
