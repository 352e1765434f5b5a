//! Stand-alone front end of the `aria-data` verbs (the same ones `headctl data` nests).

use clap::Parser;

#[derive(Debug, Parser)]
#[command(
    name = "aria-data",
    version,
    about = "Project Aria recordings to HEAD navigation samples"
)]
struct Cli {
    #[command(subcommand)]
    command: aria_data::cli::DataCommand,
}

fn main() {
    let cli = Cli::parse();
    match aria_data::cli::run(cli.command) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("aria-data: {e:#}");
            std::process::exit(1);
        }
    }
}
