//! `mneme bench` (the control suite) end to end at tiny settings: the JSON has every key the
//! issue asks for, with sane values.

use std::process::Command;

use anyhow::{Context, Result, ensure};
use serde_json::Value;

#[test]
fn bench_control_json_has_the_latency_throughput_and_oracle_keys() -> Result<()> {
    let out = Command::new(env!("CARGO_BIN_EXE_mneme"))
        .args([
            "bench",
            "--json",
            "--samples",
            "3",
            "--transitions",
            "300",
            "--epochs",
            "1",
            "--population",
            "12",
            "--horizon",
            "6",
            "--particles",
            "2",
            "--oracle-targets",
            "2",
        ])
        .output()
        .context("running mneme bench")?;
    ensure!(
        out.status.success(),
        "mneme bench failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).context("parsing the JSON")?;
    // The kernels that ran: a dispatch level this CPU has, and how the binary was built.
    let level = v["kernels"]["level"].as_str().context("kernels.level")?;
    let level = mneme::simd::Level::from_name(level).context("a known level")?;
    ensure!(level.supported(), "{level:?} ran on a CPU without it");
    ensure!(v["kernels"]["built_with_avx2_fma"].is_boolean());
    for key in ["control_step_ms", "control_step_ms_1thread"] {
        for stat in ["median", "p95"] {
            let x = v[key][stat].as_f64().context(format!("{key}.{stat}"))?;
            ensure!(x.is_finite() && x > 0.0, "{key}.{stat} = {x}");
        }
        ensure!(v[key]["p95"].as_f64() >= v[key]["median"].as_f64());
    }
    for key in [
        "rollout_rows_per_s",
        "gemm_gflops_1core",
        "rollout_fraction_of_gemm",
        "gemm_gflops_1core_peak",
        "rollout_fraction_of_gemm_peak",
        "flop_per_row_step",
        "model_step_rows_per_s",
    ] {
        let x = v[key].as_f64().context(key)?;
        ensure!(x.is_finite() && x > 0.0, "{key} = {x}");
    }
    // The reference GEMMs: the hidden layers over all 12 x 2 rows, then a head per particle.
    let shapes = v["gemm_shapes"].as_array().context("gemm_shapes")?;
    ensure!(shapes.len() == 3 + 2, "{shapes:?}");
    ensure!(shapes[1] == serde_json::json!([24, 64, 64]), "{shapes:?}");
    // 3 iterations of 12, 9 (decayed, kept elites included) and 8 (+ the mean) sequences... at
    // least the first iteration's 12 x 2 particles x 6 steps.
    let rows = v["rows_per_control_step"].as_u64().context("rows")?;
    ensure!(rows >= 12 * 2 * 6, "rows per control step {rows}");
    let icem = &v["settings"]["mpc"]["planner"]["icem"];
    ensure!(icem["population_size"] == 12 && icem["horizon"] == 6);
    ensure!(v["settings"]["mpc"]["rollout"]["num_particles"] == 2);
    let oracle = v["oracle_success"]
        .as_object()
        .context("oracle_success object")?;
    let names: Vec<&str> = oracle.keys().map(String::as_str).collect();
    ensure!(names == ["e1", "e2", "e3", "e4"], "variants {names:?}");
    for (name, rate) in oracle {
        let r = rate.as_f64().context("rate")?;
        ensure!((0.0..=1.0).contains(&r), "{name}: {r}");
        ensure!(v["oracle_details"][name]["targets"] == 2);
    }
    Ok(())
}
