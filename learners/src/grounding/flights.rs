//! Grounding along rendered instruction flights: the carrot oracle flies arena episodes, and
//! at every step the instruction's spotted references are grounded in the drone's frame
//! through the database. Each reference's mask is projected onto the ground map and
//! accumulated by element-wise max over the flight (REFERENCE.md A2's object-reference map),
//! which is what an episode log shows as the grounding map.
//!
//! Flights also measure grounding where it matters: whether each reference is read as one
//! of the objects the instruction is about, and, in frames where that object is in view,
//! whether the best-aligned proposal is on it.

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use aviary_proto::world::{LandmarkSet, WorldKind};
use aviary_proto::{Action, EpisodeRecord, VelocityCommand};
use aviary_sim::episode::vision::{BatchImagePolicy, ImageEpisodes, VisionConfig};
use aviary_sim::episode::{Command, Episode, ExpertPolicy, Policy, Task};
use aviary_sim::math::DVec2;
use aviary_sim::object_database::ObjectDatabase;
use aviary_sim::render::{Frame, Renderer};

use super::grounder::{EmbeddedDatabase, FrameGrounding, ground_frames};
use super::models::GroundingModels;
use super::reference_spotting::{ngram_affinity, spot};
use crate::LearnError;
use crate::arena_specs::oracle_specs_in;
use crate::ground_map::grid::MapGrid;
use crate::ground_map::projection::ProjectionPlan;

/// Affinity a chunk of an instruction needs to the database's phrases to be a reference.
pub const SPOT_THRESHOLD: f32 = 0.6;

/// Cells along each side of the logged grounding map.
pub const MAP_CELLS: usize = 48;

/// Visible pixels of a reference's object for a frame to count in the in-view accuracy.
pub const IN_VIEW_PIXELS: usize = 60;

/// One step of a grounded flight.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundedStep {
    /// Sim time, seconds.
    pub t: f64,
    /// The frame grounded (RGB8, row-major, the models' frame size).
    pub rgb: Vec<u8>,
    /// The frame's grounding (proposals, per-reference alignment and masks).
    pub grounding: FrameGrounding,
    /// Per reference, the grounding map so far: `MAP_CELLS^2` values (row-major, row 0 at
    /// the lowest y), the element-wise max of every frame's projected mask.
    pub maps: Vec<Vec<f32>>,
}

/// One grounded flight.
#[derive(Debug, Clone)]
pub struct GroundedFlight {
    /// The episode's record (what a log replays).
    pub record: EpisodeRecord,
    /// The instruction.
    pub instruction: String,
    /// The instruction with each reference replaced by the placeholder.
    pub placeholder_text: String,
    /// The spotted references' texts.
    pub references: Vec<String>,
    /// Names of the landmarks the instruction is about.
    pub landmarks: Vec<String>,
    /// The map's lower corner (x, y), metres, world ENU.
    pub map_origin: [f64; 2],
    /// Map side, metres.
    pub map_side_m: f64,
    /// Per step.
    pub steps: Vec<GroundedStep>,
    /// References read as one of the instruction's landmarks.
    pub named: usize,
    /// The instruction's landmarks that some reference was read as.
    pub landmarks_named: usize,
    /// `(frames, hits)`: frames where a reference's landmark was in view, and those where
    /// its best-aligned proposal was on it.
    pub in_view: (usize, usize),
}

/// Grounding measured over flights.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FlightGroundingMetrics {
    /// Episodes flown.
    pub episodes: usize,
    /// Frames grounded.
    pub frames: usize,
    /// References spotted in the instructions.
    pub references: usize,
    /// Fraction of references read as one of their instruction's landmarks.
    pub reference_accuracy: f64,
    /// Landmarks the instructions are about (per instruction, each once).
    #[serde(default)]
    pub landmarks: usize,
    /// Fraction of those that some spotted reference of their instruction was read as
    /// (the spotting's and the phrase embedding's recall together).
    #[serde(default)]
    pub landmark_recall: f64,
    /// Frames with a reference's landmark in view.
    pub in_view_frames: usize,
    /// Fraction of those where the best-aligned proposal was on that landmark.
    pub in_view_accuracy: f64,
}

impl FlightGroundingMetrics {
    /// The metrics of `flights`.
    pub fn of(flights: &[GroundedFlight]) -> Self {
        let references: usize = flights.iter().map(|f| f.references.len()).sum();
        let named: usize = flights.iter().map(|f| f.named).sum();
        let landmarks: usize = flights.iter().map(|f| f.landmarks.len()).sum();
        let landmarks_named: usize = flights.iter().map(|f| f.landmarks_named).sum();
        let (frames, hits) = flights
            .iter()
            .fold((0, 0), |(a, b), f| (a + f.in_view.0, b + f.in_view.1));
        let frac = |a: usize, b: usize| if b > 0 { a as f64 / b as f64 } else { 0.0 };
        Self {
            episodes: flights.len(),
            frames: flights.iter().map(|f| f.steps.len()).sum(),
            references,
            reference_accuracy: frac(named, references),
            landmarks,
            landmark_recall: frac(landmarks_named, landmarks),
            in_view_frames: frames,
            in_view_accuracy: frac(hits, frames),
        }
    }
}

/// The oracle, keeping every frame it sees.
struct Recording {
    experts: Vec<ExpertPolicy>,
    frames: Vec<Vec<(f64, Frame, aviary_sim::render::Camera)>>,
    vision: VisionConfig,
}

impl BatchImagePolicy for Recording {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        let mut out = Vec::with_capacity(ids.len());
        for ((&i, ep), frame) in ids.iter().zip(episodes).zip(frames) {
            let camera = ep.camera(self.vision.intrinsics, &self.vision.mount);
            self.frames[i].push((ep.time(), frame.clone(), camera));
            let c = self.experts[i].act(ep);
            out.push(match c {
                Command::Action(_) => c,
                _ => Command::Action(Action::Velocity(VelocityCommand {
                    v_forward: 0.0,
                    yaw_rate: 0.0,
                    stop: true,
                })),
            });
        }
        out
    }
}

/// The camera of grounded flights: the default mount and field of view at the models'
/// frame size.
pub fn flight_vision(models: &GroundingModels) -> VisionConfig {
    let mut vision = VisionConfig::default();
    let size = models.frame_size();
    vision.intrinsics.width = size.width as u32;
    vision.intrinsics.height = size.height as u32;
    vision
}

/// Flies the oracle on `n` arena-cage instructions (seeds from `first_seed`) whose arenas
/// hold objects of `set`, seen through [`flight_vision`], and grounds every frame's
/// references through `db`, the embedding of `database` (whose phrases spot the
/// references).
#[allow(clippy::too_many_arguments)]
pub fn grounded_flights(
    models: &GroundingModels,
    db: &EmbeddedDatabase,
    database: &ObjectDatabase,
    set: LandmarkSet,
    first_seed: u64,
    n: usize,
    renderer: &mut Renderer,
    device: &Device,
) -> Result<Vec<GroundedFlight>, LearnError> {
    let size = models.frame_size();
    let vision = flight_vision(models);
    let specs = oracle_specs_in(
        WorldKind::ArenaCage,
        set,
        aviary_proto::world::StartHeading::default(),
        first_seed,
        n,
    );
    let db_phrases: Vec<String> = database
        .entries()
        .iter()
        .flat_map(|e| e.phrases().iter().cloned())
        .collect();
    let episodes: Vec<Episode> = specs
        .iter()
        .map(Episode::new)
        .collect::<Result<_, _>>()
        .map_err(|e| LearnError::Sim(e.to_string()))?;
    let mut policy = Recording {
        experts: (0..episodes.len()).map(|_| ExpertPolicy::new()).collect(),
        frames: vec![Vec::new(); episodes.len()],
        vision: vision.clone(),
    };
    let mut batch = ImageEpisodes::from_episodes(episodes, vision.clone());
    batch
        .run_batched(renderer, &mut policy)
        .map_err(|e| LearnError::Sim(e.to_string()))?;
    let flown = batch.into_episodes();
    let affinity = ngram_affinity(&db_phrases);
    let mut out = Vec::with_capacity(flown.len());
    for (ep, frames) in flown.iter().zip(policy.frames) {
        let Task::Arena(a) = ep.task() else {
            return Err(LearnError::Sim(
                "grounded flights fly arena episodes".into(),
            ));
        };
        let spotted = spot(&a.instruction.text, &affinity, SPOT_THRESHOLD);
        let texts: Vec<String> = spotted.references.iter().map(|r| r.text.clone()).collect();
        let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
        let posteriors = db.reference_posteriors(models, &refs, device)?;
        let references: Vec<(String, Vec<f32>)> = texts.iter().cloned().zip(posteriors).collect();
        let ids: Vec<u32> = a
            .instruction
            .segments
            .iter()
            .flat_map(|s| s.landmarks.iter().copied())
            .collect();
        let about: Vec<(&str, u32)> = a
            .arena
            .landmarks
            .iter()
            .filter(|l| ids.contains(&l.object_id))
            .map(|l| (l.def.name, l.object_id))
            .collect();
        let mut named = 0;
        let mut truth: Vec<Option<u32>> = Vec::with_capacity(references.len());
        for (_, pr) in &references {
            let best = (0..pr.len()).max_by(|&x, &y| pr[x].total_cmp(&pr[y]));
            let id = best.and_then(|o| {
                about
                    .iter()
                    .find(|(n, _)| *n == db.names[o])
                    .map(|(_, id)| *id)
            });
            named += usize::from(id.is_some());
            truth.push(id);
        }
        let world = &a.arena.world;
        let side = (world.bounds_max - world.bounds_min).max_element();
        let grid = MapGrid::global(world.bounds_min, side, MAP_CELLS);
        let mut maps = vec![vec![0f32; MAP_CELLS * MAP_CELLS]; references.len()];
        let mut steps = Vec::with_capacity(frames.len());
        let mut in_view = (0, 0);
        for chunk in frames.chunks(32) {
            let rgbs: Vec<&[u8]> = chunk.iter().map(|(_, f, _)| f.rgb.as_slice()).collect();
            let grounded = ground_frames(models, db, &rgbs, &references, device)?;
            for ((t, frame, camera), g) in chunk.iter().zip(grounded) {
                let plan = ProjectionPlan::new(&grid, camera, (size.width, size.height), 1.0);
                for (k, r) in g.references.iter().enumerate() {
                    // As project_mask, with the frame's plan shared by its references.
                    let cells = plan.sampler.sample_plane(&r.mask);
                    for (m, v) in maps[k].iter_mut().zip(cells) {
                        *m = m.max(v);
                    }
                    let Some(id) = truth[k] else { continue };
                    if frame.pixels_of(id) < IN_VIEW_PIXELS {
                        continue;
                    }
                    in_view.0 += 1;
                    let on = r.best.is_some_and(|b| {
                        let px = &g.proposals[b].pixels;
                        let mine = px.iter().filter(|&&i| frame.ids[i as usize] == id).count();
                        2 * mine > px.len()
                    });
                    in_view.1 += usize::from(on);
                }
                steps.push(GroundedStep {
                    t: *t,
                    rgb: frame.rgb.clone(),
                    grounding: g,
                    maps: maps.clone(),
                });
            }
        }
        out.push(GroundedFlight {
            record: ep.record(),
            instruction: a.instruction.text.clone(),
            placeholder_text: spotted.text,
            references: texts,
            landmarks: about.iter().map(|(n, _)| n.to_string()).collect(),
            map_origin: [world.bounds_min.x, world.bounds_min.y],
            map_side_m: side,
            steps,
            named,
            landmarks_named: about
                .iter()
                .filter(|(_, id)| truth.contains(&Some(*id)))
                .count(),
            in_view,
        });
    }
    Ok(out)
}

/// A per-pixel mask (row-major, `size` = (width, height)) seen by `camera`, projected onto
/// the ground cells of `grid`: each cell's centre projected into the image and the mask
/// read there bilinearly (0 where the cell is out of view). What a flight accumulates per
/// reference.
pub fn project_mask(
    grid: &MapGrid,
    camera: &aviary_sim::render::Camera,
    mask: &[f32],
    size: (usize, usize),
) -> Vec<f32> {
    ProjectionPlan::new(grid, camera, size, 1.0)
        .sampler
        .sample_plane(mask)
}

/// The map cell of a world point (for tests and readers of the maps).
pub fn map_cell(origin: [f64; 2], side_m: f64, p: DVec2) -> Option<(usize, usize)> {
    MapGrid::global(DVec2::from_array(origin), side_m, MAP_CELLS).cell_of(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use aviary_sim::math::DVec3;
    use aviary_sim::render::{Camera, Intrinsics, Randomisation, Scene};
    use aviary_sim::world::World;
    use aviary_sim::world::arena::place_landmark;
    use aviary_sim::world::landmarks::CATALOGUE;

    /// A landmark's exact mask, projected onto the ground map, covers the landmark's base
    /// and what it hides behind it from the camera, and nothing beside it.
    #[test]
    fn a_projected_mask_lands_on_its_object() -> Result<(), LearnError> {
        let size = 4.7;
        let mut world = World::new(WorldKind::ArenaCage, DVec2::ZERO, DVec2::splat(size), size);
        let base = DVec2::new(3.0, 2.35);
        let id = place_landmark(&mut world, &CATALOGUE[0], base, 0.0, 1.0);
        world.finish();
        let intrinsics = Intrinsics::default();
        let eye = DVec3::new(1.0, 2.35, 0.7);
        let camera = Camera::looking(intrinsics, eye, 0.0, 0.25);
        let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
        let scene = Scene::new(&world, 1, &Randomisation::default());
        let frame = renderer
            .render_one(&scene, camera)
            .map_err(|e| LearnError::Sim(e.to_string()))?;
        assert!(frame.pixels_of(id) > 100, "the landmark is in view");
        let mask: Vec<f32> = frame
            .ids
            .iter()
            .map(|&i| f32::from(u8::from(i == id)))
            .collect();
        let grid = MapGrid::global(DVec2::ZERO, size, MAP_CELLS);
        let cells = project_mask(
            &grid,
            &camera,
            &mask,
            (intrinsics.width as usize, intrinsics.height as usize),
        );
        let (r, c) = grid
            .cell_of(base)
            .ok_or_else(|| LearnError::Sim("off the map".into()))?;
        assert!(
            cells[r * MAP_CELLS + c] > 0.5,
            "the base cell: {}",
            cells[r * MAP_CELLS + c]
        );
        let radius = CATALOGUE[0].footprint_radius();
        for row in 0..MAP_CELLS {
            for col in 0..MAP_CELLS {
                if cells[row * MAP_CELLS + col] <= 0.5 {
                    continue;
                }
                let p = grid.cell_centre(row, col);
                // Nothing nearer the camera than the object's front, nothing off to the side
                // of its silhouette's shadow.
                assert!(
                    p.x >= base.x - radius - 0.15,
                    "cell at {p:?} in front of the object"
                );
                let spread = (radius + 0.15) * (p.x - eye.x) / (base.x - eye.x);
                assert!(
                    (p.y - base.y).abs() <= spread,
                    "cell at {p:?} beside the object"
                );
            }
        }
        Ok(())
    }
}
