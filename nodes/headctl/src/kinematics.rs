//! `headctl kinematics fk|ik --urdf FILE`: JSON lines on stdin, JSON lines on stdout (see nodes/ik/README.md).
//! All the work is in `ik::cli`; this module only maps the clap subcommand onto it.

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum KinematicsCommand {
    /// Joint states (JSON lines) → every frame's world pose and the centre of mass.
    Fk {
        #[arg(long)]
        urdf: PathBuf,
    },
    /// IK problems (JSON lines) → solution, status, residuals, iterations, solve time.
    Ik {
        #[arg(long)]
        urdf: PathBuf,
    },
}

/// Exit code 0 when every line was answered, 1 when some lines could not be used (their answer says why).
pub fn run(cmd: KinematicsCommand) -> Result<i32> {
    let (stdin, stdout) = (std::io::stdin().lock(), std::io::stdout().lock());
    let summary = match cmd {
        KinematicsCommand::Fk { urdf } => ik::cli::run_fk(&urdf, stdin, stdout)?,
        KinematicsCommand::Ik { urdf } => ik::cli::run_ik(&urdf, stdin, stdout)?,
    };
    if summary.errors > 0 {
        eprintln!(
            "{} of {} lines could not be used (see their \"error\")",
            summary.errors, summary.lines
        );
        return Ok(1);
    }
    Ok(0)
}
