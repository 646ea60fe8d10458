//! `sdfm config reference`: every configuration's keys, defaults and reasons (docs/config.md).

use sdfm::Result;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Print the configuration reference (Markdown; docs/config.md is this output).
    Reference,
}

pub fn run(command: Command) -> Result<()> {
    match command {
        Command::Reference => print!("{}", sdfm::config_reference::markdown()),
    }
    Ok(())
}
