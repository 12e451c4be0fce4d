//! `safeturn`: the command line over the library. It parses the arguments and hands each
//! command to its function in [`cli`]; the work is in the library (`src/lib.rs`).

mod cli;

use clap::Parser;

use cli::{Cli, Command};
use safeturn::error::Result;
use safeturn::params::Params;

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

/// Runs one command with the default parameters.
fn run(cli: Cli) -> Result<()> {
    let params = Params::default();
    match cli.command {
        Command::Eval(c) => c.run(&params),
        Command::Train(c) => c.run(&params),
        Command::Plot(c) => c.run(),
        Command::Check(c) => c.run(&params),
        Command::Run(c) => c.run(&params),
        Command::Render(c) => c.run(&params),
        Command::Obstacles(c) => c.run(&params),
        Command::Table(c) => c.run(),
        Command::Map(c) => c.run(&params),
        Command::TrainBelief(c) => c.run(&params),
        Command::TrackEval(c) => c.run(&params),
        Command::RenderBelief(c) => c.run(&params),
        Command::Bench(c) => c.run(&params),
        Command::Fidelity(c) => c.run(&params),
        Command::Report(args) => safeturn::report::run(&args),
        Command::SumoWorker(c) => c.run(&params),
    }
}
