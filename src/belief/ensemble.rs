//! The ensemble-of-RNNs belief updater (paper §III-C; original-implementation.md §7): per
//! entity kind (car, pedestrian) five LSTMs, each trained on its own data set, run as
//! per-entity trackers (the original's evaluated 12 → 5 variant, here 15 → 6, see
//! [`super::encode`]).
//!
//! Tracker bookkeeping on each step (`MultipleAgentsTracker`):
//! - every detected id has a tracker (five recurrent states) fed its detection;
//! - a tracked id that is not detected (lost) is fed the "not detected" encoding and kept while
//!   its mean presence exceeds the threshold, then dropped for good;
//! - for each building (one if there is none) one car and one pedestrian tracker are fed the
//!   "not detected" encoding from the start: they look for entities hidden behind it;
//! - member k's hypothesis is its predicted state when its presence output exceeds the
//!   threshold, absent otherwise; the track's presence is the members' mean.
//! - **visibility gate** (not in the original; [`EnsembleUpdater::visibility_gate`], on by
//!   default): a hypothesis of a hidden-entity tracker that lies in plain sight of the ego is
//!   set to absent, since such an entity would have been detected (up to the miss rate). The
//!   scaled-down networks place hidden cars in view ~10 m from the junction, and without the
//!   gate the rule-based ego waits for them until the timeout in scenario b (docs/belief.md).
//!   The same holds for a lost track after [`LOST_GATE_MISSES`] consecutive misses, and a new
//!   id first detected where the ego cannot see is not tracked (it can only be a phantom);
//!   without these, phantoms of an occluded scene turn into permanent hidden-car trackers.
//!   Likewise a lost track detected fewer than [`CONFIRM_HITS`] times is dropped after
//!   [`LOST_GATE_MISSES`] misses (M-of-N track confirmation).

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::dataset::{Kind, car_kin, ped_kin};
use super::encode::{
    Encoder, INPUTS, JOINT_INPUTS, JOINT_OUTPUTS, Kin, OUTPUTS, SLOT_OUTPUTS, Variant,
};
use super::{Belief, BeliefUpdater, PRESENCE_THRESHOLD, Track};
use crate::error::{Error, Result};
use crate::map::Map;
use crate::rnn::{Lstm, Scratch, Shape, State};
use crate::scene::{Car, EntityId, OnCrossing, Pedestrian};
use crate::sensor::Observation;

/// File format version of `ensemble.bin` for per-entity models of both kinds (the header has
/// no `variant` or `kinds` field; these files are unchanged from the first format).
pub const FORMAT_VERSION: u32 = 1;
/// File format version of models with a `variant` (joint) or `kinds` (one kind only) header
/// field. This build reads both versions; older builds refuse version 2 by its number.
pub const FORMAT_VERSION_VARIANT: u32 = 2;
const MAGIC: &[u8; 8] = b"STBELIEF";

/// Ids of the hidden-entity trackers: cars from here, pedestrians from `HIDDEN_PED_ID`.
pub const HIDDEN_CAR_ID: EntityId = super::HIDDEN_ID_BASE;
pub const HIDDEN_PED_ID: EntityId = super::HIDDEN_ID_BASE + 100_000_000;

/// Consecutive misses after which a lost track's hypotheses in plain sight are dropped.
pub const LOST_GATE_MISSES: u32 = 3;

/// Detections after which a track is confirmed (kept while lost and out of sight).
pub const CONFIRM_HITS: u32 = 3;

/// What a model file was trained with, and its integrity data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnsembleMeta {
    pub version: u32,
    pub shape: Shape,
    pub members: usize,
    /// Trajectories per member (each member has its own).
    pub trajectories: usize,
    pub validation_trajectories: usize,
    pub steps: u32,
    pub epochs: usize,
    pub batch: usize,
    pub lr: f32,
    pub seed: u64,
    pub birth: f64,
    pub sensor: String,
    /// Final validation loss of each car member, then each pedestrian member (joint variant:
    /// each joint member, the sum of both slots' losses).
    pub val_loss: Vec<f64>,
    pub train_seconds: f64,
    /// FNV-1a of the little-endian f32 weights, car members first.
    pub checksum: String,
    /// Per-entity trackers (default, and all version-1 files) or the joint model.
    #[serde(default, skip_serializing_if = "is_per_entity")]
    pub variant: Variant,
    /// Kinds trained (per-entity variant; a one-kind file cannot serve as the updater).
    #[serde(default = "both_kinds", skip_serializing_if = "is_both_kinds")]
    pub kinds: Vec<String>,
}

fn is_per_entity(v: &Variant) -> bool {
    *v == Variant::PerEntity
}

pub fn both_kinds() -> Vec<String> {
    vec!["car".into(), "pedestrian".into()]
}

fn is_both_kinds(k: &[String]) -> bool {
    k == both_kinds().as_slice()
}

impl EnsembleMeta {
    /// The file format version this header needs.
    pub fn needed_version(&self) -> u32 {
        if is_per_entity(&self.variant) && is_both_kinds(&self.kinds) {
            FORMAT_VERSION
        } else {
            FORMAT_VERSION_VARIANT
        }
    }
}

/// Per-entity variant: five car networks and five pedestrian networks (`joint` empty).
/// Joint variant: five car + pedestrian networks in `joint` (`car`, `ped` empty).
#[derive(Debug, Clone, PartialEq)]
pub struct EnsembleModel {
    pub meta: EnsembleMeta,
    pub car: Vec<Lstm<f32>>,
    pub ped: Vec<Lstm<f32>>,
    pub joint: Vec<Lstm<f32>>,
}

fn weight_bytes(nets: &[&Lstm<f32>]) -> Vec<u8> {
    let mut out = Vec::new();
    for n in nets {
        for p in &n.params {
            out.extend_from_slice(&p.to_le_bytes());
        }
    }
    out
}

impl EnsembleModel {
    pub const FILE: &'static str = "ensemble.bin";

    pub fn nets(&self, kind: Kind) -> &[Lstm<f32>] {
        match kind {
            Kind::Car => &self.car,
            Kind::Pedestrian => &self.ped,
        }
    }

    /// Whether two models have bit-identical weights and the same shapes and checksum.
    pub fn same_weights(&self, other: &EnsembleModel) -> bool {
        let bits = |a: &[Lstm<f32>], b: &[Lstm<f32>]| {
            a.len() == b.len()
                && a.iter().zip(b).all(|(x, y)| {
                    x.shape == y.shape
                        && x.params.len() == y.params.len()
                        && x.params
                            .iter()
                            .zip(&y.params)
                            .all(|(p, q)| p.to_bits() == q.to_bits())
                })
        };
        bits(&self.car, &other.car)
            && bits(&self.ped, &other.ped)
            && bits(&self.joint, &other.joint)
            && self.meta.checksum == other.meta.checksum
    }

    fn all(&self) -> Vec<&Lstm<f32>> {
        self.car
            .iter()
            .chain(&self.ped)
            .chain(&self.joint)
            .collect()
    }

    /// Loads `dir` and checks that it holds a model of `variant` with both kinds, so that it
    /// can serve as that variant's updater.
    pub fn load_variant(dir: &Path, variant: Variant) -> Result<Self> {
        let m = Self::load(dir)?;
        let path = if dir.is_dir() {
            dir.join(Self::FILE)
        } else {
            dir.to_path_buf()
        };
        if m.meta.variant != variant {
            let how = match variant {
                Variant::PerEntity => "safeturn train-belief",
                Variant::Joint => "safeturn train-belief --joint",
            };
            return Err(Error::Other(format!(
                "{}: a {} belief model, but a {} model is needed (train one with {how})",
                path.display(),
                m.meta.variant.name(),
                variant.name()
            )));
        }
        if !is_both_kinds(&m.meta.kinds) {
            return Err(Error::Other(format!(
                "{}: only {} networks; the updater needs car and pedestrian networks (retrain with safeturn train-belief without --kinds)",
                path.display(),
                m.meta.kinds.join(", ")
            )));
        }
        Ok(m)
    }

    pub fn checksum(&self) -> String {
        format!("{:016x}", crate::seed::fnv1a(&weight_bytes(&self.all())))
    }

    /// Writes `dir/ensemble.bin` (magic, version, header length, JSON header, f32 weights) and
    /// a readable copy of the header as `dir/settings.json`.
    pub fn save(&mut self, dir: &Path) -> Result<PathBuf> {
        let werr = |p: &Path| {
            let p = p.to_path_buf();
            move |e| Error::Write { path: p, source: e }
        };
        std::fs::create_dir_all(dir).map_err(werr(dir))?;
        self.meta.checksum = self.checksum();
        self.meta.version = self.meta.needed_version();
        // Short decimals, so that the header survives a JSON round trip exactly.
        let round = |x: f64| {
            if x.is_finite() && x != 0.0 {
                let k = 10f64.powi(5 - x.abs().log10().floor() as i32);
                (x * k).round() / k
            } else {
                x
            }
        };
        for v in &mut self.meta.val_loss {
            *v = round(*v);
        }
        self.meta.train_seconds = round(self.meta.train_seconds);
        let header = serde_json::to_vec(&self.meta).map_err(|e| Error::Other(e.to_string()))?;
        let path = dir.join(Self::FILE);
        let mut f = std::fs::File::create(&path).map_err(werr(&path))?;
        f.write_all(MAGIC).map_err(werr(&path))?;
        f.write_all(&self.meta.version.to_le_bytes())
            .map_err(werr(&path))?;
        f.write_all(&(header.len() as u64).to_le_bytes())
            .map_err(werr(&path))?;
        f.write_all(&header).map_err(werr(&path))?;
        f.write_all(&weight_bytes(&self.all()))
            .map_err(werr(&path))?;
        let pretty =
            serde_json::to_string_pretty(&self.meta).map_err(|e| Error::Other(e.to_string()))?;
        let sp = dir.join("settings.json");
        std::fs::write(&sp, pretty + "\n").map_err(werr(&sp))?;
        Ok(path)
    }

    /// Loads `dir/ensemble.bin` (or the file itself), checking magic, version, shapes, length,
    /// checksum and finiteness.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = if dir.is_dir() {
            dir.join(Self::FILE)
        } else {
            dir.to_path_buf()
        };
        let bad = |msg: String| {
            Error::Other(format!(
                "{}: {msg} (retrain with safeturn train-belief)",
                path.display()
            ))
        };
        let mut bytes = Vec::new();
        std::fs::File::open(&path)
            .and_then(|mut f| f.read_to_end(&mut bytes))
            .map_err(|e| {
                Error::Other(format!(
                    "cannot read the belief ensemble {}: {e} (train one with safeturn train-belief, or pass --models DIR)",
                    path.display()
                ))
            })?;
        if bytes.len() < 20 || &bytes[0..8] != MAGIC {
            return Err(bad("not a belief ensemble file".into()));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if version != FORMAT_VERSION && version != FORMAT_VERSION_VARIANT {
            return Err(bad(format!(
                "format version {version}, this build reads {FORMAT_VERSION} and {FORMAT_VERSION_VARIANT}"
            )));
        }
        let hlen = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes")) as usize;
        if bytes.len() < 20 + hlen {
            return Err(bad("truncated header".into()));
        }
        let meta: EnsembleMeta = serde_json::from_slice(&bytes[20..20 + hlen])
            .map_err(|e| bad(format!("bad header: {e}")))?;
        if meta.version != version || meta.needed_version() != version {
            return Err(bad(format!(
                "header says version {} and variant {} (kinds {}), the file is version {version}",
                meta.version,
                meta.variant.name(),
                meta.kinds.join(", ")
            )));
        }
        let s = meta.shape;
        let (ni, no) = match meta.variant {
            Variant::PerEntity => (INPUTS, OUTPUTS),
            Variant::Joint => (JOINT_INPUTS, JOINT_OUTPUTS),
        };
        if s.inputs != ni || s.outputs != no {
            return Err(bad(format!(
                "{} networks have {} inputs and {} outputs, the encoder needs {ni} and {no}",
                meta.variant.name(),
                s.inputs,
                s.outputs
            )));
        }
        if meta.members == 0 || s.hidden == 0 || s.dense == 0 {
            return Err(bad("empty networks".into()));
        }
        let has = |k: &str| meta.kinds.iter().any(|x| x == k);
        let unknown = meta.kinds.iter().any(|k| k != "car" && k != "pedestrian");
        if meta.kinds.is_empty()
            || unknown
            || (meta.variant == Variant::Joint && !is_both_kinds(&meta.kinds))
        {
            return Err(bad(format!("bad kinds {:?}", meta.kinds)));
        }
        let nets_per_member = match meta.variant {
            Variant::PerEntity => usize::from(has("car")) + usize::from(has("pedestrian")),
            Variant::Joint => 1,
        };
        let weights = &bytes[20 + hlen..];
        let want = nets_per_member * meta.members * s.len() * 4;
        if weights.len() != want {
            return Err(bad(format!(
                "{} weight bytes, the header's shapes need {want}",
                weights.len()
            )));
        }
        let sum = format!("{:016x}", crate::seed::fnv1a(weights));
        if sum != meta.checksum {
            return Err(bad(format!(
                "checksum {sum} differs from the header's {}",
                meta.checksum
            )));
        }
        let floats: Vec<f32> = weights
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect();
        if floats.iter().any(|x| !x.is_finite()) {
            return Err(bad("non-finite weights".into()));
        }
        let mut nets = floats.chunks_exact(s.len()).map(|c| Lstm {
            shape: s,
            params: c.to_vec(),
        });
        let (mut car, mut ped, mut joint) = (Vec::new(), Vec::new(), Vec::new());
        match meta.variant {
            Variant::PerEntity => {
                if has("car") {
                    car = nets.by_ref().take(meta.members).collect();
                }
                if has("pedestrian") {
                    ped = nets.collect();
                }
            }
            Variant::Joint => joint = nets.collect(),
        }
        Ok(EnsembleModel {
            meta,
            car,
            ped,
            joint,
        })
    }
}

/// A car hypothesis from a decoded network output.
fn car_hyp(id: EntityId, k: &Kin) -> Car {
    Car {
        id,
        pos: k.pos,
        heading: k.heading,
        speed: k.speed,
        route: None,
    }
}

/// Whether a car hypothesis lies on no car route (the checker would count it as absent).
fn off_routes(map: &Map, c: &Car) -> bool {
    let mut m = Vec::new();
    map.match_car_routes(c.pos, c.heading, &mut m);
    m.is_empty()
}

/// A pedestrian hypothesis from a decoded network output, matched to a crossing. A
/// hypothesis that lands on no crossing (or a car's on no route) while the road user is
/// detected this step is replaced by the detection: the checker counts such a hypothesis as
/// absent, and a detected road user must not vanish from the shield's view because the
/// network's estimate strayed (its first steps, from a zero state, stray most).
fn ped_hyp(map: &Map, id: EntityId, k: &Kin) -> Pedestrian {
    Pedestrian {
        id,
        pos: k.pos,
        heading: k.heading,
        speed: k.speed,
        on: map.match_crossing(k.pos, k.heading).map(|m| OnCrossing {
            crossing: m.crossing,
            s: m.s,
            t: m.t,
            dir: m.dir,
        }),
    }
}

/// One tracked entity: a recurrent state per member.
#[derive(Debug, Clone)]
struct Tracker {
    id: EntityId,
    kind: Kind,
    /// For a hidden-entity tracker ([`super::is_hidden`] id), the building it looks behind.
    hidden: Option<usize>,
    states: Vec<State<f32>>,
    outputs: Vec<[f32; OUTPUTS]>,
    presence: f64,
    observed: bool,
    /// Consecutive steps without a detection.
    misses: u32,
    /// Detections so far.
    hits: u32,
    /// This step's detection, if any.
    seen: Option<Kin>,
}

pub struct EnsembleUpdater {
    model: Arc<EnsembleModel>,
    threshold: f64,
    /// Drop hypotheses of hidden-entity trackers that the ego could see.
    pub visibility_gate: bool,
    trackers: Vec<Tracker>,
    started: bool,
    scratch: Scratch<f32>,
    belief: Belief,
}

impl EnsembleUpdater {
    pub fn new(model: Arc<EnsembleModel>) -> Self {
        EnsembleUpdater {
            model,
            threshold: PRESENCE_THRESHOLD,
            visibility_gate: true,
            trackers: Vec::new(),
            started: false,
            scratch: Scratch::default(),
            belief: Belief::empty(),
        }
    }

    fn tracker(&self, id: EntityId, kind: Kind, hidden: Option<usize>) -> Tracker {
        let nets = self.model.nets(kind);
        Tracker {
            id,
            kind,
            hidden,
            states: nets.iter().map(Lstm::zero_state).collect(),
            outputs: vec![[0.0; OUTPUTS]; nets.len()],
            presence: 0.0,
            observed: false,
            misses: 0,
            hits: 0,
            seen: None,
        }
    }

    /// Number of live trackers (hidden-entity trackers included).
    pub fn tracker_count(&self) -> usize {
        self.trackers.len()
    }
}

impl BeliefUpdater for EnsembleUpdater {
    fn name(&self) -> &'static str {
        "ensemble"
    }

    fn reset(&mut self, _seed: u64) {
        self.trackers.clear();
        self.started = false;
        self.belief = Belief::empty();
    }

    fn update(&mut self, map: &Map, observation: &Observation) {
        let enc = Encoder::new(map);
        let scene = &observation.scene;
        if !self.started {
            self.started = true;
            let n = scene.obstacles.len().max(1);
            for j in 0..n {
                let hidden = (!scene.obstacles.is_empty()).then_some(j);
                let c = self.tracker(HIDDEN_CAR_ID + j as u32, Kind::Car, hidden);
                let p = self.tracker(HIDDEN_PED_ID + j as u32, Kind::Pedestrian, hidden);
                self.trackers.push(c);
                self.trackers.push(p);
            }
        }
        for t in &mut self.trackers {
            t.observed = false;
            t.seen = None;
        }
        let detections = scene
            .cars
            .iter()
            .map(|c| (c.id, Kind::Car, car_kin(c)))
            .chain(
                scene
                    .pedestrians
                    .iter()
                    .map(|p| (p.id, Kind::Pedestrian, ped_kin(p))),
            );
        let mut inputs: Vec<(usize, [f32; INPUTS])> = Vec::new();
        let front = crate::sensor::ego_front(map, &scene.ego);
        for (id, kind, kin) in detections {
            let i = match self
                .trackers
                .iter()
                .position(|t| t.id == id && t.kind == kind)
            {
                Some(i) => i,
                None if self.visibility_gate
                    && !crate::sensor::line_of_sight(front, kin.pos, &scene.obstacles) =>
                {
                    // A first detection where the ego cannot see: not a real road user.
                    continue;
                }
                None => {
                    let t = self.tracker(id, kind, None);
                    self.trackers.push(t);
                    self.trackers.len() - 1
                }
            };
            self.trackers[i].observed = true;
            self.trackers[i].seen = Some(kin);
            self.trackers[i].misses = 0;
            self.trackers[i].hits = self.trackers[i].hits.saturating_add(1);
            inputs.push((i, enc.input(&scene.ego, Some(kin), scene.obstacles.first())));
        }
        for (i, t) in self.trackers.iter_mut().enumerate() {
            if !t.observed {
                t.misses = t.misses.saturating_add(1);
                let obstacle = match t.hidden {
                    Some(j) => scene.obstacles.get(j),
                    None => scene.obstacles.first(),
                };
                inputs.push((i, enc.input(&scene.ego, None, obstacle)));
            }
        }
        let model = &self.model;
        for (i, x) in inputs {
            let t = &mut self.trackers[i];
            let nets = model.nets(t.kind);
            let mut sum = 0.0;
            for (k, net) in nets.iter().enumerate() {
                net.step(&x, &mut t.states[k], &mut self.scratch, &mut t.outputs[k]);
                sum += enc.decode(&t.outputs[k]).1;
            }
            t.presence = sum / nets.len() as f64;
        }
        let thr = self.threshold;
        self.trackers
            .retain(|t| t.observed || t.presence > thr || super::is_hidden(t.id));
        let mut cars = Vec::new();
        let mut peds = Vec::new();
        let gate = self.visibility_gate;
        let in_view = |hidden: bool, pos| {
            gate && hidden && crate::sensor::line_of_sight(front, pos, &scene.obstacles)
        };
        let mut drop: Vec<(EntityId, Kind)> = Vec::new();
        // A lost track all of whose hypotheses were gated is gone for good.
        // So is an unconfirmed one (fewer than CONFIRM_HITS detections) after as many misses:
        // a real road user in sight is detected 9 times in 10, a phantom once.
        fn lost_gone<T>(t: &Tracker, hyps: &[Option<T>], gate: bool) -> bool {
            !t.observed
                && !super::is_hidden(t.id)
                && t.misses >= LOST_GATE_MISSES
                && gate
                && (hyps.iter().all(Option::is_none) || t.hits < CONFIRM_HITS)
        }
        for t in &self.trackers {
            // Hidden-entity trackers, and lost ones after LOST_GATE_MISSES misses (a real road
            // user in plain sight is missed that often with probability 0.1^3).
            let hid = super::is_hidden(t.id) || t.misses >= LOST_GATE_MISSES;
            match t.kind {
                Kind::Car => {
                    let hyps: Vec<Option<Car>> = t
                        .outputs
                        .iter()
                        .map(|y| {
                            let (k, p) = enc.decode(y);
                            (p > thr && !in_view(hid, k.pos)).then(|| {
                                let h = car_hyp(t.id, &k);
                                match t.seen {
                                    Some(o) if off_routes(map, &h) => car_hyp(t.id, &o),
                                    _ => h,
                                }
                            })
                        })
                        .collect();
                    if lost_gone(t, &hyps, gate) {
                        drop.push((t.id, t.kind));
                        continue;
                    }
                    cars.push(Track {
                        id: t.id,
                        presence: t.presence,
                        hyps,
                        observed: t.observed,
                    });
                }
                Kind::Pedestrian => {
                    let hyps: Vec<Option<Pedestrian>> = t
                        .outputs
                        .iter()
                        .map(|y| {
                            let (k, p) = enc.decode(y);
                            (p > thr && !in_view(hid, k.pos)).then(|| {
                                let h = ped_hyp(map, t.id, &k);
                                match t.seen {
                                    Some(o) if h.on.is_none() => ped_hyp(map, t.id, &o),
                                    _ => h,
                                }
                            })
                        })
                        .collect();
                    if lost_gone(t, &hyps, gate) {
                        drop.push((t.id, t.kind));
                        continue;
                    }
                    peds.push(Track {
                        id: t.id,
                        presence: t.presence,
                        hyps,
                        observed: t.observed,
                    });
                }
            }
        }
        if !drop.is_empty() {
            self.trackers
                .retain(|t| !drop.iter().any(|&(id, k)| t.id == id && t.kind == k));
        }
        self.belief = Belief::from_tracks(
            map,
            scene.step,
            scene.ego,
            scene.obstacles.clone(),
            cars,
            peds,
            thr,
        );
    }

    fn belief(&self) -> &Belief {
        &self.belief
    }
}

/// The joint car + pedestrian model as an updater, for scenes with at most one car and one
/// pedestrian (the held-out trajectories of `track-eval`): the car slot is fed the first
/// detected car, the pedestrian slot the first detected pedestrian, as in training. There is no
/// assignment of ids to slots, so it cannot serve scenes with several cars; it is therefore not
/// an `--updater` of `eval` or `run`.
///
/// Each slot gives one track: its id is the id last detected in that slot (or the hidden-entity
/// id before any detection), its presence the members' mean, member k's hypothesis its decoded
/// state when its presence exceeds the threshold. With the visibility gate, a slot's hypotheses
/// in plain sight of the ego are dropped after [`LOST_GATE_MISSES`] consecutive misses (the
/// rule for the per-entity updater's lost tracks).
pub struct JointUpdater {
    model: Arc<EnsembleModel>,
    threshold: f64,
    pub visibility_gate: bool,
    states: Vec<State<f32>>,
    outputs: Vec<[f32; JOINT_OUTPUTS]>,
    ids: [Option<EntityId>; 2],
    misses: [u32; 2],
    scratch: Scratch<f32>,
    belief: Belief,
}

impl JointUpdater {
    /// Fails unless `model` is a joint model.
    pub fn new(model: Arc<EnsembleModel>) -> Result<Self> {
        if model.meta.variant != Variant::Joint || model.joint.is_empty() {
            return Err(Error::InvalidArgument(format!(
                "the joint updater needs a joint model (safeturn train-belief --joint), got a {} model",
                model.meta.variant.name()
            )));
        }
        let states = model.joint.iter().map(Lstm::zero_state).collect();
        let outputs = vec![[0.0; JOINT_OUTPUTS]; model.joint.len()];
        Ok(JointUpdater {
            model,
            threshold: PRESENCE_THRESHOLD,
            visibility_gate: true,
            states,
            outputs,
            ids: [None; 2],
            misses: [0; 2],
            scratch: Scratch::default(),
            belief: Belief::empty(),
        })
    }
}

impl BeliefUpdater for JointUpdater {
    fn name(&self) -> &'static str {
        "joint"
    }

    fn reset(&mut self, _seed: u64) {
        for (st, net) in self.states.iter_mut().zip(&self.model.joint) {
            *st = net.zero_state();
        }
        self.ids = [None; 2];
        self.misses = [0; 2];
        self.belief = Belief::empty();
    }

    fn update(&mut self, map: &Map, observation: &Observation) {
        let enc = Encoder::new(map);
        let scene = &observation.scene;
        let car = scene.cars.first();
        let ped = scene.pedestrians.first();
        let seen = [car.map(car_kin), ped.map(ped_kin)];
        for (j, id) in [car.map(|c| c.id), ped.map(|p| p.id)]
            .into_iter()
            .enumerate()
        {
            if id.is_some() {
                self.ids[j] = id;
                self.misses[j] = 0;
            } else {
                self.misses[j] = self.misses[j].saturating_add(1);
            }
        }
        let mut x = [0f32; JOINT_INPUTS];
        enc.input_slots(&scene.ego, &seen, scene.obstacles.first(), &mut x);
        for (k, net) in self.model.joint.iter().enumerate() {
            net.step(
                &x,
                &mut self.states[k],
                &mut self.scratch,
                &mut self.outputs[k],
            );
        }
        let thr = self.threshold;
        let front = crate::sensor::ego_front(map, &scene.ego);
        let n = self.outputs.len() as f64;
        let slot = |j: usize| -> (f64, Vec<Option<Kin>>) {
            let r = j * SLOT_OUTPUTS..(j + 1) * SLOT_OUTPUTS;
            let gated = self.visibility_gate && self.misses[j] >= LOST_GATE_MISSES;
            let mut sum = 0.0;
            let hyps = self
                .outputs
                .iter()
                .map(|y| {
                    let (k, p) = enc.decode(&y[r.clone()]);
                    sum += p;
                    let in_view =
                        gated && crate::sensor::line_of_sight(front, k.pos, &scene.obstacles);
                    (p > thr && !in_view).then_some(k)
                })
                .collect();
            (sum / n, hyps)
        };
        let (pc, hc) = slot(0);
        let (pp, hp) = slot(1);
        let car_id = self.ids[0].unwrap_or(HIDDEN_CAR_ID);
        let ped_id = self.ids[1].unwrap_or(HIDDEN_PED_ID);
        let cars = vec![Track {
            id: car_id,
            presence: pc,
            hyps: hc.iter().map(|h| h.map(|k| car_hyp(car_id, &k))).collect(),
            observed: self.misses[0] == 0,
        }];
        let peds = vec![Track {
            id: ped_id,
            presence: pp,
            hyps: hp
                .iter()
                .map(|h| h.map(|k| ped_hyp(map, ped_id, &k)))
                .collect(),
            observed: self.misses[1] == 0,
        }];
        self.belief = Belief::from_tracks(
            map,
            scene.step,
            scene.ego,
            scene.obstacles.clone(),
            cars,
            peds,
            thr,
        );
    }

    fn belief(&self) -> &Belief {
        &self.belief
    }
}
