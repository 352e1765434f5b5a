//! Prints the goal residual per iteration for the first problem of a JSON-lines file (debugging aid).
use std::sync::Arc;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let model = Arc::new(ik::cli::load_model(std::path::Path::new(&args[1])).unwrap());
    let text = std::fs::read_to_string(&args[2]).unwrap();
    let mut p: ik::cli::ProblemJson = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    for k in 1..=40 {
        p.options.max_iterations = k;
        p.options.stall_iterations = 1000;
        let out = ik::cli::solve_problem(&model, &p).unwrap();
        println!("{k} best {:.4}", out.position_residual_m);
    }
}
