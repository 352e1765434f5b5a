//! `headctl bag record | play | info | reindex`: rosbag2 (MCAP) bags, a thin front for the `bag` crate
//! (nodes/bag, whose README documents the verbs and the format).

pub use ::bag::cli::BagCommand;

/// Runs one `bag` verb; the exit code is 2 for a wrong argument, 1 for any other failure.
pub fn run(cmd: BagCommand) -> anyhow::Result<i32> {
    ::bag::cli::init_logging();
    match ::bag::cli::run(cmd) {
        Ok(()) => Ok(0),
        Err(e) => {
            eprintln!("headctl bag: {e:#}");
            Ok(::bag::cli::exit_code(&e))
        }
    }
}
