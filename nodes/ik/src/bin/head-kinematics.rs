//! `head-kinematics fk|ik --urdf FILE`: the same as `headctl kinematics`, for scripts.
fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    std::process::exit(ik::cli::main_with_args(&args));
}
