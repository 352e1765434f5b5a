//! `navigation_eval --dataset DIR --model M [--out FILE]`: open-loop evaluation of an ONNX
//! navigation model on a dataset of `headctl data aria` (the paper's Table 3 metric: 10 poses
//! predicted at every frame and rolled out, mean position error, success when the final error is
//! under 0.6 m). Prints the table and writes the full report (per clip and per sample) as JSON.
//! Exit codes: 0 ok, 2 bad argument (dataset, model), 1 evaluation failed.

use std::path::PathBuf;

use clap::Parser;
use navigation::eval::{evaluate, Dataset};
use navigation::onnx_model::{OnnxError, OnnxNavigator};

#[derive(Parser)]
#[command(
    about = "Open-loop evaluation of a navigation ONNX model (success rate and mean position error)"
)]
struct Args {
    /// Dataset folder (manifest.json, samples.jsonl, images/).
    #[arg(long)]
    dataset: PathBuf,
    /// The ONNX model (navigation contract v1).
    #[arg(long)]
    model: PathBuf,
    /// Where the JSON report goes.
    #[arg(long, default_value = "navigation_eval.json")]
    out: PathBuf,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// libonnxruntime.so (default: $ORT_DYLIB_PATH).
    #[arg(long)]
    ort_library: Option<PathBuf>,
}

fn main() {
    let args = Args::parse();
    let usage = |what: &str, e: &dyn std::fmt::Display| -> ! {
        eprintln!("error: {what}: {e:#}");
        std::process::exit(2)
    };
    let dataset = Dataset::load(&args.dataset).unwrap_or_else(|e| usage("--dataset", &e));
    let mut model = OnnxNavigator::load(&args.model, args.threads, args.ort_library.as_deref())
        .unwrap_or_else(|e| match e {
            OnnxError::Runtime(_) => usage("--ort-library", &e),
            _ => usage("--model", &e),
        });
    let report = match evaluate(&dataset, &mut model) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    };
    println!("{}", report.table());
    let json = serde_json::to_string_pretty(&report).expect("report serialises");
    if let Err(e) = std::fs::write(&args.out, json) {
        eprintln!("error: cannot write {}: {e}", args.out.display());
        std::process::exit(1);
    }
    println!("report written to {}", args.out.display());
}
