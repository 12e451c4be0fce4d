//! `fidelity` and the hidden `sumo-worker`: the mirror against SUMO on the same seeded
//! episodes, and one worker process of `eval --world sumo`.

use std::sync::Arc;

use clap::Args;

use safeturn::error::Result;
use safeturn::params::Params;
use safeturn::policy::PolicyKind;
use safeturn::world::sumo::batch;

use super::args::{MapArgs, SumoArgs, TableArgs};

/// The options of `fidelity`.
#[derive(Args)]
pub struct FidelityCmd {
    #[command(flatten)]
    pub args: safeturn::fidelity::Args,
    #[command(flatten)]
    pub sumo: SumoArgs,
    #[command(flatten)]
    pub map: MapArgs,
    #[command(flatten)]
    pub table: TableArgs,
}
impl FidelityCmd {
    /// Runs the comparison and writes its report to `--out`.
    pub fn run(self, params: &Params) -> Result<()> {
        let cfg = self.args.config(self.sumo.options()?)?;
        let map = Arc::new(self.map.load(params)?);
        let ctx = self.table.context(&map, params, &[cfg.policy])?;
        safeturn::fidelity::command(&map, params, &cfg, &ctx, &self.args.out)
    }
}

/// The options of `sumo-worker`.
#[derive(Args)]
pub struct SumoWorkerCmd {
    #[command(flatten)]
    pub sumo: SumoArgs,
    #[command(flatten)]
    pub map: MapArgs,
    #[command(flatten)]
    pub table: TableArgs,
}
impl SumoWorkerCmd {
    /// Serves tasks on stdin/stdout until stdin closes.
    pub fn run(self, params: &Params) -> Result<()> {
        let map = Arc::new(self.map.load(params)?);
        let m = map.clone();
        let table = self.table;
        let p = *params;
        let context = move |pk: PolicyKind| table.context(&m, &p, &[pk]);
        batch::worker_main(map, *params, self.sumo.options()?, &context)
    }
}
