//! One PVN2 flight watched decision by decision (the server's live flights): what it flies
//! ([`FlightPlan`]: a layout, an instruction typed or generated, a start pose), and the loop
//! that flies it ([`fly_watched`]). The episode is built exactly as an evaluation builds the
//! one instruction of an instruction file, and flown by the evaluation's own loop
//! ([`super::eval::fly`]), so a live flight of an instruction scores what `aviary eval pvn2
//! --instructions` scores for it; the watcher sees each decision (and may end the flight)
//! before the drone carries it out.

use aviary_proto::world::WorldKind;
use aviary_proto::{
    Action, EpisodeSpec, FieldError, Outcome, PolicySpec, VelocityCommand, WorldSpec,
};
use aviary_sim::episode::vision::{BatchImagePolicy, VisionConfig};
use aviary_sim::episode::{Command, Episode, Task};
use aviary_sim::instructions::{InstructionRecord, InstructionSet};
use aviary_sim::math::{DVec2, DVec3};
use aviary_sim::quadrotor::QuadrotorParams;
use aviary_sim::render::{Frame, Renderer};
use aviary_sim::world::arena::Arena;

use super::eval::{EpisodeResult, EvalCase, EvalSet, episode_result, fly};
use super::policy::{Pvn2Policy, STOP, VisitationFrame, VisitationTrace};
use crate::LearnError;
pub use crate::flight_watch::Watch;

/// Most characters of a typed instruction.
pub const MAX_INSTRUCTION_CHARS: usize = 500;

/// Where the drone starts: metres in world ENU and heading, radians (0: facing +x, east).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartPose {
    /// East, metres.
    pub x: f64,
    /// North, metres.
    pub y: f64,
    /// Heading, radians counter-clockwise from east.
    pub yaw: f64,
}

/// What a live flight flies: one instruction record (a layout, the text, and the
/// ground-truth path when the instruction was generated; a typed one has only its start).
#[derive(Debug, Clone, PartialEq)]
pub struct FlightPlan {
    /// The instruction as an instruction file would hold it.
    pub record: InstructionRecord,
    /// Whether `record.path` is a ground-truth path (a generated instruction).
    pub ground_truth: bool,
}

/// The generated layout and instruction of `seed` in `world`'s preset: the arena and
/// instruction of the episode `EpisodeSpec::new(preset(world), seed, expert)`.
pub fn generated_layout(
    world: WorldKind,
    seed: u64,
) -> Result<(Arena, InstructionRecord), LearnError> {
    if world == WorldKind::Orchard {
        return Err(LearnError::Invalid(FieldError::new(
            "world",
            "layouts with instructions are arena worlds: arena-cage or arena-large",
        )));
    }
    let spec = EpisodeSpec::new(WorldSpec::preset(world), seed, PolicySpec::Expert);
    let episode = Episode::new(&spec).map_err(|e| LearnError::Sim(e.to_string()))?;
    let Task::Arena(a) = episode.task() else {
        return Err(LearnError::Sim(format!("{world:?} did not build an arena")));
    };
    let record = InstructionRecord::from_instruction(world, &a.arena, &a.instruction);
    Ok((a.arena.clone(), record))
}

impl FlightPlan {
    /// The generated instruction of layout `seed` in `world`, with its ground-truth path (so
    /// the flight is scored), from its own start unless `start` says.
    pub fn generated(
        world: WorldKind,
        seed: u64,
        start: Option<StartPose>,
    ) -> Result<Self, LearnError> {
        let (arena, mut record) = generated_layout(world, seed)?;
        if let Some(s) = start {
            check_start(&arena, s)?;
            if let Some(first) = record.path.first_mut() {
                *first = [s.x, s.y];
            }
            record.start_yaw = Some(s.yaw);
        }
        Ok(Self {
            record,
            ground_truth: true,
        })
    }

    /// `text` typed for layout `seed` of `world`, flown from `start` (default: where that
    /// layout's generated instruction starts). It has no ground-truth path: the flight is
    /// not scored, only described.
    pub fn typed(
        world: WorldKind,
        seed: u64,
        text: &str,
        start: Option<StartPose>,
    ) -> Result<Self, LearnError> {
        check_text(text)?;
        let (arena, generated) = generated_layout(world, seed)?;
        let start = match start {
            Some(s) => {
                check_start(&arena, s)?;
                s
            }
            None => {
                let p = generated.path.first().copied().unwrap_or_default();
                StartPose {
                    x: p[0],
                    y: p[1],
                    yaw: generated.start_yaw.unwrap_or(0.0),
                }
            }
        };
        Ok(Self {
            record: InstructionRecord {
                text: text.trim().to_string(),
                path: vec![[start.x, start.y]],
                start_yaw: Some(start.yaw),
                segments: Vec::new(),
                ..generated
            },
            ground_truth: false,
        })
    }

    /// The start pose.
    pub fn start(&self) -> StartPose {
        let p = self.record.path.first().copied().unwrap_or_default();
        StartPose {
            x: p[0],
            y: p[1],
            yaw: self.record.start_yaw.unwrap_or(0.0),
        }
    }

    /// The episode to fly, built as the first instruction of an instruction file is (the
    /// same scene and start as `aviary eval pvn2 --instructions` on this one record).
    pub fn case(&self) -> Result<EvalCase, LearnError> {
        if self.ground_truth {
            let set = EvalSet::File {
                set: InstructionSet {
                    instructions: vec![self.record.clone()],
                },
                limit: None,
            };
            return set
                .cases(0..1)?
                .pop()
                .ok_or_else(|| LearnError::Sim("no episode for the instruction".into()));
        }
        // The same construction for a record without a path: a free instruction.
        let r = &self.record;
        let spec = EpisodeSpec::new(WorldSpec::preset(r.world), 0, PolicySpec::Expert);
        let arena = r.arena().map_err(|e| LearnError::Sim(e.to_string()))?;
        let s = self.start();
        let instruction =
            aviary_sim::instructions::Instruction::free(&r.text, DVec2::new(s.x, s.y), s.yaw);
        let episode = Episode::with_task(
            &spec,
            Task::arena(arena, instruction),
            QuadrotorParams::default(),
        )
        .map_err(|e| LearnError::Sim(e.to_string()))?;
        Ok(EvalCase {
            episode,
            segments: 1,
        })
    }
}

/// An instruction a flight can fly: not empty, at most [`MAX_INSTRUCTION_CHARS`].
pub fn check_text(text: &str) -> Result<(), LearnError> {
    let n = text.trim().chars().count();
    let problem = if n == 0 {
        "must not be empty".to_string()
    } else if n > MAX_INSTRUCTION_CHARS {
        format!("{n} characters; at most {MAX_INSTRUCTION_CHARS}")
    } else {
        return Ok(());
    };
    Err(LearnError::Invalid(FieldError::new("instruction", problem)))
}

/// A start pose inside the arena, clear of every landmark.
fn check_start(arena: &Arena, s: StartPose) -> Result<(), LearnError> {
    let bad = |field: &str, problem: String| {
        Err(LearnError::Invalid(FieldError::new(
            format!("start.{field}"),
            problem,
        )))
    };
    let r = QuadrotorParams::default().collision_radius_m;
    let (lo, hi) = (arena.world.bounds_min, arena.world.bounds_max);
    for (field, v, lo, hi) in [("x", s.x, lo.x, hi.x), ("y", s.y, lo.y, hi.y)] {
        if !v.is_finite() || v < lo + r || v > hi - r {
            return bad(
                field,
                format!(
                    "{v} m is outside the arena ({:.2}..{:.2} m)",
                    lo + r,
                    hi - r
                ),
            );
        }
    }
    if !s.yaw.is_finite() {
        return bad("yaw", "must be a finite angle in radians".into());
    }
    let p = DVec3::new(s.x, s.y, arena.config.flight_height_m);
    let (clearance, id) = arena.world.clearance(p, 1.0);
    if clearance <= r {
        let name = arena
            .landmarks
            .iter()
            .find(|l| Some(l.object_id) == id)
            .map_or("an obstacle", |l| l.def.name);
        return bad(
            "x",
            format!(
                "({:.2}, {:.2}) is inside {name}: the drone needs {r} m of clearance",
                s.x, s.y
            ),
        );
    }
    Ok(())
}

/// One decision of a watched flight, before the drone carries it out.
pub struct Decision<'a> {
    /// Decision number, from 0.
    pub index: usize,
    /// The episode as it was when deciding (pose, sim time).
    pub episode: &'a Episode,
    /// What the camera saw.
    pub frame: &'a Frame,
    /// The command.
    pub command: VelocityCommand,
    /// Stage 2's P(stop).
    pub p_stop: f32,
    /// Stage 1's distributions so far on the flight's global map: the last step is this
    /// decision's.
    pub trace: Option<&'a VisitationTrace>,
}

impl Decision<'_> {
    /// Stage 1's distributions at this decision.
    pub fn visitation(&self) -> Option<&VisitationFrame> {
        self.trace?.steps.last()
    }
}

struct Watched<'a, 'w> {
    policy: &'a mut Pvn2Policy,
    watch: &'a mut (dyn FnMut(&Decision<'_>) -> Watch + 'w),
    index: usize,
    cancelled: bool,
}

impl BatchImagePolicy for Watched<'_, '_> {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        let decisions = self.policy.decide(ids, episodes, frames);
        let mut out = Vec::with_capacity(decisions.len());
        for (k, d) in decisions.into_iter().enumerate() {
            let (Some(&id), Some(episode), Some(frame)) =
                (ids.get(k), episodes.get(k), frames.get(k))
            else {
                out.push(Command::Action(Action::Velocity(STOP)));
                continue;
            };
            let decision = Decision {
                index: self.index,
                episode,
                frame,
                command: d.command,
                p_stop: d.p_stop,
                trace: self.policy.trace(id),
            };
            let command = if self.cancelled || (self.watch)(&decision) == Watch::Stop {
                self.cancelled = true;
                STOP
            } else {
                d.command
            };
            out.push(Command::Action(Action::Velocity(command)));
        }
        self.index += 1;
        out
    }
}

/// A flown live flight.
pub struct FlownFlight {
    /// The episode, flown.
    pub episode: Episode,
    /// Whether the watcher ended it.
    pub cancelled: bool,
    /// Its scores when the plan had a ground-truth path (and the flight was not cancelled).
    pub result: Option<EpisodeResult>,
}

/// Flies `plan` with `policy` (a recording policy for one episode), telling `watch` each
/// decision.
pub fn fly_watched(
    renderer: &mut Renderer,
    plan: &FlightPlan,
    vision: &VisionConfig,
    policy: &mut Pvn2Policy,
    watch: &mut dyn FnMut(&Decision<'_>) -> Watch,
) -> Result<FlownFlight, LearnError> {
    let case = plan.case()?;
    let mut watched = Watched {
        policy,
        watch,
        index: 0,
        cancelled: false,
    };
    let mut flown = fly(renderer, vec![case.episode], vision, &mut watched)?;
    let cancelled = watched.cancelled;
    let episode = flown
        .pop()
        .ok_or_else(|| LearnError::Sim("the flight returned no episode".into()))?;
    let result = (plan.ground_truth && !cancelled)
        .then(|| episode_result(&episode, case.segments))
        .flatten();
    Ok(FlownFlight {
        episode,
        cancelled,
        result,
    })
}

/// How a flight ended, as the summary says it.
pub fn ending(episode: &Episode, cancelled: bool) -> &'static str {
    if cancelled {
        return "cancelled";
    }
    match episode.outcome() {
        Some(Outcome::Timeout) => "timed-out",
        Some(Outcome::Crash) => "crashed",
        Some(Outcome::LeftPath) => "left-path",
        Some(Outcome::Success | Outcome::Missed) | None => "stopped",
    }
}

/// The layout's landmarks the instruction names (any of their phrases, with or without the
/// article), each with its distance from where the drone ended, metres.
pub fn named_landmarks(episode: &Episode, text: &str) -> Vec<(String, f64)> {
    let Task::Arena(a) = episode.task() else {
        return Vec::new();
    };
    let lower = format!(" {} ", crate::text::tokenize(text).join(" "));
    let end = episode.pose();
    let end = DVec2::new(end.position[0], end.position[1]);
    a.arena
        .landmarks
        .iter()
        .filter(|l| {
            l.def.phrases.iter().any(|p| {
                let words = crate::text::tokenize(p);
                let bare = words
                    .iter()
                    .skip_while(|w| *w == "the")
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(" ");
                !bare.is_empty() && lower.contains(&format!(" {bare} "))
            })
        })
        .map(|l| (l.def.name.to_string(), (l.position - end).length()))
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn typed_instructions_are_checked_and_start_where_the_generated_one_does() {
        let err = |r: Result<FlightPlan, LearnError>| match r {
            Err(LearnError::Invalid(f)) => f.field,
            other => panic!("{:?}", other.map(|p| p.record.text)),
        };
        let w = WorldKind::ArenaCage;
        assert_eq!(err(FlightPlan::typed(w, 3, "   ", None)), "instruction");
        assert_eq!(
            err(FlightPlan::typed(w, 3, &"a".repeat(501), None)),
            "instruction"
        );
        let start = |x, y| Some(StartPose { x, y, yaw: 0.0 });
        assert_eq!(
            err(FlightPlan::typed(w, 3, "go", start(-1.0, 2.0))),
            "start.x"
        );
        assert_eq!(
            err(FlightPlan::typed(w, 3, "go", start(2.0, 99.0))),
            "start.y"
        );
        let (arena, generated) = generated_layout(w, 3).unwrap();
        let l = &arena.landmarks[0];
        assert_eq!(
            err(FlightPlan::typed(
                w,
                3,
                "go",
                start(l.position.x, l.position.y)
            )),
            "start.x"
        );
        let plan = FlightPlan::typed(w, 3, "fly to the tree", None).unwrap();
        assert!(!plan.ground_truth);
        assert_eq!(plan.record.path, vec![generated.path[0]]);
        assert_eq!(plan.record.layout, generated.layout);
        let g = FlightPlan::generated(w, 3, None).unwrap();
        assert_eq!(g.record, generated);
        assert!(g.case().is_ok() && plan.case().is_ok());
    }

    #[test]
    fn named_landmarks_match_phrases_as_words() {
        let plan = FlightPlan::generated(WorldKind::ArenaCage, 5, None).unwrap();
        let case = plan.case().unwrap();
        let Task::Arena(a) = case.episode.task() else {
            panic!("an arena");
        };
        let l = &a.arena.landmarks[0];
        let phrase = l.def.phrases[0];
        let named = named_landmarks(&case.episode, &format!("Go to {}.", phrase.to_uppercase()));
        assert!(named.iter().any(|(n, _)| n == l.def.name), "{named:?}");
        let start = case.episode.pose();
        let d = (l.position - DVec2::new(start.position[0], start.position[1])).length();
        let got = named.iter().find(|(n, _)| n == l.def.name).unwrap().1;
        assert!((got - d).abs() < 1e-9);
        assert!(named_landmarks(&case.episode, "hover here").is_empty());
    }
}
