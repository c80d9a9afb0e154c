//! `tools`: the command line people use to run, measure and study the controller.

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "tools",
    version,
    about = "Launch, measure and study the motion controller"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match cli.command {}
}
