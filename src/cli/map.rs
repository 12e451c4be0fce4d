//! `map`: print what the map derived from the network.

use clap::Args;

use safeturn::error::Result;
use safeturn::params::Params;

use super::args::MapArgs;

/// The options of `map`.
#[derive(Args)]
pub struct MapCmd {
    #[command(flatten)]
    pub map: MapArgs,
}
impl MapCmd {
    /// Loads the map and prints its description.
    pub fn run(self, params: &Params) -> Result<()> {
        let map = self.map.load(params)?;
        print!("{}", map.describe());
        Ok(())
    }
}
