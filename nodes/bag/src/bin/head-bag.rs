//! Stand-alone form of `headctl bag …` (same library, same arguments).

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "head-bag",
    about = "Record, replay and inspect rosbag2 (MCAP) bags"
)]
struct Cli {
    #[command(subcommand)]
    command: bag::cli::BagCommand,
}

fn main() {
    bag::cli::init_logging();
    let cli = Cli::parse();
    if let Err(e) = bag::cli::run(cli.command) {
        eprintln!("head-bag: {e:#}");
        std::process::exit(bag::cli::exit_code(&e));
    }
}
