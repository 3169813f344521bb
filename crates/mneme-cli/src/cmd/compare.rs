//! `mneme compare --agents a,b --seeds 0..9 --out DIR`: every agent on the identical episodes
//! of every seed (one sweep per agent, `DIR/AGENT/seed-N`, resumable like `mneme sweep`), then
//! `DIR/comparison.json`, `DIR/comparison.md` and the chart `DIR/comparison.svg` (and `.png`).

use anyhow::{Context, Result, ensure};
use clap::Args;
use mneme::experiment::AgentKind;
use mneme::report::{AgentFigures, COMPARISON_JSON, Comparison, load_run, svg_to_png};

use super::sweep::{Job, SweepArgs, parse_seeds, run_jobs};

/// Arguments of `mneme compare`.
#[derive(Args)]
pub struct CompareArgs {
    /// The agents, comma-separated (default: all: memory, oracle_dynamics, single_model,
    /// latest_model, independent_window, aleatoric_only, epistemic_only, cusum,
    /// ensemble_memory).
    #[arg(long, value_delimiter = ',')]
    agents: Option<Vec<AgentKind>>,
    /// Seeds, settings, output folder and jobs, as for `mneme sweep`.
    #[command(flatten)]
    sweep: SweepArgs,
}

/// Runs `mneme compare`.
pub fn run(args: CompareArgs) -> Result<()> {
    let agents = args
        .agents
        .clone()
        .unwrap_or_else(|| AgentKind::ALL.to_vec());
    ensure!(!agents.is_empty(), "--agents names no agent");
    let mut unique = Vec::new();
    for a in agents {
        if !unique.contains(&a) {
            unique.push(a);
        }
    }
    let seeds = parse_seeds(&args.sweep.seeds)?;
    ensure!(args.sweep.jobs >= 1, "--jobs must be at least 1");
    // Seed by seed, every agent on each: a comparison cut short holds all agents on the
    // seeds it finished.
    let mut jobs = Vec::new();
    for &seed in &seeds {
        for &agent in &unique {
            let mut config = args.sweep.config(seed)?;
            config.agent_kind = agent;
            jobs.push(Job {
                label: format!("{} seed {seed}", agent.name()),
                config,
                dir: args
                    .sweep
                    .out
                    .join(agent.name())
                    .join(format!("seed-{seed}")),
            });
        }
    }
    for agent in &unique {
        let dir = args.sweep.out.join(agent.name());
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    run_jobs(&jobs, args.sweep.jobs)?;
    let mut figures = Vec::new();
    for &agent in &unique {
        let runs = jobs
            .iter()
            .filter(|job| job.config.agent_kind == agent)
            .map(|job| {
                let run = load_run(&job.dir)
                    .with_context(|| format!("reading the run {}", job.dir.display()))?;
                Ok((job.dir.display().to_string(), run))
            })
            .collect::<Result<Vec<_>>>()?;
        figures.push(AgentFigures::new(agent.name(), &runs));
    }
    let comparison = Comparison {
        seeds,
        jobs: args.sweep.jobs,
        agents: figures,
    };
    let markdown = comparison.markdown();
    let svg = comparison.chart_svg();
    let write = |name: &str, bytes: &[u8]| -> Result<()> {
        let path = args.sweep.out.join(name);
        mneme::io::atomic_write(&path, bytes).with_context(|| format!("writing {}", path.display()))
    };
    write(
        COMPARISON_JSON,
        serde_json::to_string_pretty(&comparison)?.as_bytes(),
    )?;
    write("comparison.md", markdown.as_bytes())?;
    write("comparison.svg", svg.as_bytes())?;
    write("comparison.png", &svg_to_png(&svg, 2.0)?)?;
    outln!("{markdown}")?;
    outln!(
        "comparison: {} ({}, comparison.md, comparison.svg, comparison.png)",
        args.sweep.out.display(),
        COMPARISON_JSON
    )?;
    Ok(())
}
