//! `render`, `render-belief` and `obstacles`: draw one step of an episode, draw the belief of
//! an occluded car over several frames (the paper's Fig. 4), write a building for SUMO.

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;

use safeturn::belief::{UpdaterKind, UpdaterSpec};
use safeturn::error::{Error, Result};
use safeturn::params::Params;
use safeturn::scenario::Scenario;
use safeturn::world::WorldKind;

use super::args::{Episode, EpisodeArgs, MapArgs, default_models};

/// The options of `render`.
#[derive(Args)]
pub struct RenderCmd {
    #[arg(long, default_value = "mirror")]
    pub world: String,
    #[arg(long, default_value = "b")]
    pub scenario: String,
    #[command(flatten)]
    pub ep: EpisodeArgs,
    /// Step to draw (the last step is drawn if the episode ends earlier).
    #[arg(long, default_value_t = 0)]
    pub step: u32,
    #[arg(long, default_value = "scene.svg")]
    pub out: PathBuf,
}
impl RenderCmd {
    /// Runs the episode to the step and writes its SVG.
    pub fn run(self, params: &Params) -> Result<()> {
        WorldKind::parse(&self.world)?;
        let sc = Scenario::get(&self.scenario)?;
        let Episode {
            pk,
            uk,
            spec,
            map,
            ctx,
            seed,
            episode,
        } = self.ep.resolve(params)?;
        let frame = safeturn::render::capture(
            &map,
            params,
            &sc,
            pk,
            &ctx,
            &spec,
            safeturn::seed::episode_seed(seed, sc.name, episode),
            self.step,
        )?;
        let title = format!(
            "scenario {} · seed {seed} · episode {episode} · step {} ({:.1} s) · {} + {}",
            sc.name,
            frame.truth.step,
            f64::from(frame.truth.step) * params.dt,
            pk.name(),
            uk.name()
        );
        let svg = safeturn::render::svg(&map, &frame, &title);
        safeturn::io::write_text(&self.out, svg)?;
        let blocked = frame.sight_lines.iter().filter(|l| !l.visible).count();
        println!(
            "wrote {} (step {}, {} road users, {} occluded, {} observed, {} phantoms)",
            self.out.display(),
            frame.truth.step,
            frame.sight_lines.len(),
            blocked,
            frame.observation.real_count(),
            frame.observation.phantom_count()
        );
        Ok(())
    }
}

/// The options of `render-belief`.
#[derive(Args)]
pub struct RenderBeliefCmd {
    #[arg(long, default_value = "b")]
    pub scenario: String,
    #[arg(long, default_value = "ensemble")]
    pub updater: String,
    #[arg(long, default_value_os_t = default_models())]
    pub models: PathBuf,
    /// Ego policy: stay (wait at the stop line, as the paper's figure) or rule-based.
    #[arg(long, default_value = "stay")]
    pub ego: String,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, default_value_t = 0)]
    pub episode: u64,
    /// Steps to draw, comma-separated.
    #[arg(long, default_value = "0,10,20,30,40,50")]
    pub frames: String,
    #[arg(long, default_value = "docs/fig4_belief.svg")]
    pub out: PathBuf,
    #[command(flatten)]
    pub map: MapArgs,
}
impl RenderBeliefCmd {
    /// Captures the frames and writes the SVG.
    pub fn run(self, params: &Params) -> Result<()> {
        let sc = Scenario::get(&self.scenario)?;
        let uk = UpdaterKind::parse(&self.updater)?;
        let spec = UpdaterSpec::load(uk, &self.models)?;
        let stay = match self.ego.as_str() {
            "stay" => true,
            "rule-based" => false,
            _ => {
                return Err(Error::InvalidArgument(format!(
                    "unknown --ego '{}'; valid: stay, rule-based",
                    self.ego
                )));
            }
        };
        let frames: Vec<u32> = self
            .frames
            .split(',')
            .map(|f| {
                f.trim().parse::<u32>().map_err(|_| {
                    Error::InvalidArgument(format!("--frames: '{f}' is not a step number"))
                })
            })
            .collect::<Result<_>>()?;
        let map = Arc::new(self.map.load(params)?);
        let (seed, episode) = (self.seed, self.episode);
        let ep_seed = safeturn::seed::episode_seed(seed, sc.name, episode);
        let snaps =
            safeturn::render::capture_belief(&map, params, &sc, &spec, ep_seed, stay, &frames)?;
        let title = format!(
            "scenario {} · seed {seed} · episode {episode} · {} updater · ego {}",
            sc.name,
            spec.name(),
            self.ego
        );
        let svg = safeturn::render::belief_svg(&map, &snaps, &title);
        safeturn::io::write_text(&self.out, svg)?;
        println!("wrote {} ({} frames)", self.out.display(), snaps.len());
        Ok(())
    }
}

/// The options of `obstacles`.
#[derive(Args)]
pub struct ObstaclesCmd {
    /// west|east
    #[arg(long)]
    pub side: String,
    /// Width of the building along the main road (m).
    #[arg(long, default_value_t = 18.75)]
    pub width: f64,
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub map: MapArgs,
}
impl ObstaclesCmd {
    /// Writes the building's `<poly>` file.
    pub fn run(self, params: &Params) -> Result<()> {
        use safeturn::obstacles::{Side, building, to_poly_xml};
        let side = match self.side.as_str() {
            "west" => Side::West,
            "east" => Side::East,
            _ => {
                return Err(Error::InvalidArgument(format!(
                    "unknown side '{}'; valid: west, east",
                    self.side
                )));
            }
        };
        let map = self.map.load(params)?;
        let xml = to_poly_xml(&[building(&map, side, self.width)?]);
        safeturn::io::write_text(&self.out, xml)?;
        println!("wrote {}", self.out.display());
        Ok(())
    }
}
