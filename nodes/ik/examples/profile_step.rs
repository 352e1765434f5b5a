//! Runs a JSON-lines problem file through the library and prints time and solver counts.
//! cargo run --release -p ik --example profile_step -- urdf/g1_29dof.urdf problems.jsonl [repeats]
use std::sync::Arc;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let model = Arc::new(ik::cli::load_model(std::path::Path::new(&args[1])).unwrap());
    let text = std::fs::read_to_string(&args[2]).unwrap();
    let problems: Vec<ik::cli::ProblemJson> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let repeats: usize = args.get(3).map_or(1, |r| r.parse().expect("repeats"));
    let started = Instant::now();
    let mut iterations = 0;
    for _ in 0..repeats {
        for p in &problems {
            iterations += ik::cli::solve_problem(&model, p).unwrap().iterations;
        }
    }
    println!(
        "{} problems x {repeats}, {iterations} iterations, {:.1} us/iteration, {:?}",
        problems.len(),
        started.elapsed().as_secs_f64() / iterations as f64 * 1e6,
        ik::solver_statistics()
    );
}
