//! Random instructions over an arena layout, with ground-truth paths that keep clear of
//! every landmark and the walls.

use rand::RngExt;
use rand::seq::{IndexedRandom, SliceRandom};

use crate::math::{DVec2, wrap_angle};
use crate::path;
use crate::rng::SimRng;
use crate::world::arena::{Arena, Landmark};
use crate::world::occlusion::HALF_FOV_RAD;
use aviary_proto::world::StartHeading;

use super::phrasing::{Turn, paragraph, sentence};
use super::{Instruction, Segment, SegmentKind};

/// Geometry of generated paths, metres. [`GeneratorParams::for_arena`] scales the cage values
/// with the arena's landmark scale.
#[derive(Debug, Clone, PartialEq)]
pub struct GeneratorParams {
    /// Smallest distance from a path point to any landmark footprint edge.
    pub clearance: f64,
    /// Smallest distance from a path point to the arena walls.
    pub wall_margin: f64,
    /// Where a "towards" path ends: this far from the landmark's footprint edge.
    pub stop_gap: f64,
    /// Distance from the footprint edge at which a "pass" path goes by.
    pub pass_gap: f64,
    /// Distance from the footprint edge of an "around" arc.
    pub around_gap: f64,
    /// Shortest segment path.
    pub min_length: f64,
    /// Longest segment path.
    pub max_length: f64,
    /// Spacing of path samples.
    pub step: f64,
}

impl GeneratorParams {
    /// Parameters for an arena (cage values times `landmark_scale`).
    pub fn for_arena(arena: &Arena) -> Self {
        let k = arena.config.landmark_scale;
        Self {
            clearance: 0.42 * k,
            wall_margin: 0.3 * k,
            stop_gap: 0.42 * k,
            pass_gap: 0.5 * k,
            around_gap: 0.5 * k,
            min_length: 0.6 * k,
            max_length: (0.9 * arena.config.size_m).min(4.5 * k),
            step: 0.04 * k,
        }
    }
}

/// Radius of the loop the carrot planner flies when turning around from rest, metres at cage
/// scale (v_max / 3 at 1 rad/s, REFERENCE.md A).
const LOOP_RADIUS: f64 = 0.35;

/// A phrase for `l` that no other landmark of the layout shares.
fn phrase(arena: &Arena, l: &Landmark, rng: &mut SimRng) -> String {
    let unique: Vec<&str> = l
        .def
        .phrases
        .iter()
        .copied()
        .filter(|p| {
            !arena
                .landmarks
                .iter()
                .any(|o| o.object_id != l.object_id && o.def.phrases.contains(p))
        })
        .collect();
    let pool: &[&str] = if unique.is_empty() {
        l.def.phrases
    } else {
        &unique
    };
    pool.choose(rng)
        .copied()
        .unwrap_or("the landmark")
        .to_string()
}

fn path_is_clear(arena: &Arena, p: &GeneratorParams, pts: &[DVec2]) -> bool {
    pts.iter().all(|q| {
        arena.wall_clearance(*q) >= p.wall_margin
            && arena.footprint_clearance(*q, None) >= p.clearance - 1e-9
    })
}

fn unit(a: f64) -> DVec2 {
    DVec2::new(a.cos(), a.sin())
}

/// Left normal of a direction.
fn left_of(d: DVec2) -> DVec2 {
    DVec2::new(-d.y, d.x)
}

/// An arc around `c` of radius `r` from angle `a0` sweeping `sweep` radians (sign = direction).
fn arc(c: DVec2, r: f64, a0: f64, sweep: f64, step: f64) -> Vec<DVec2> {
    let n = ((sweep.abs() * r) / step).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| c + unit(a0 + sweep * i as f64 / n as f64) * r)
        .collect()
}

/// Where `target` lies for a drone at `from` heading `heading` (radians, world frame), and
/// whether its camera sees that direction. `None`: the drone will face along the segment's
/// path (an `along-path` start), so the target counts as straight ahead.
fn turn_to(from: DVec2, heading: Option<f64>, target: DVec2) -> (Turn, bool) {
    let Some(h) = heading else {
        return (Turn::Straight, true);
    };
    let d = target - from;
    let bearing = wrap_angle(d.y.atan2(d.x) - h);
    (Turn::of_bearing(bearing), bearing.abs() < HALF_FOV_RAD)
}

fn towards(
    arena: &Arena,
    p: &GeneratorParams,
    from: DVec2,
    heading: Option<f64>,
    l: &Landmark,
    rng: &mut SimRng,
) -> Option<Segment> {
    let to_l = l.position - from;
    let dist = to_l.length();
    let u = to_l / dist;
    let end = l.position - u * (l.radius + p.stop_gap);
    let pts = path::resample(&[from, end], p.step);
    let len = path::length(&pts);
    if len < p.min_length || len > p.max_length || !path_is_clear(arena, p, &pts) {
        return None;
    }
    let (turn, in_view) = turn_to(from, heading, l.position);
    let a = phrase(arena, l, rng);
    Some(Segment {
        kind: SegmentKind::Towards,
        text: sentence(SegmentKind::Towards, turn, in_view, &a, "", rng),
        landmarks: vec![l.object_id],
        path: pts,
    })
}

fn pass(
    arena: &Arena,
    p: &GeneratorParams,
    from: DVec2,
    heading: Option<f64>,
    l: &Landmark,
    keep_left: bool,
    rng: &mut SimRng,
) -> Option<Segment> {
    let to_l = l.position - from;
    let dist = to_l.length();
    if dist < l.radius + p.pass_gap + 0.5 * p.min_length {
        return None;
    }
    let u = to_l / dist;
    // Landmark on the left means the path runs along the landmark's right-hand side.
    let side = if keep_left { -left_of(u) } else { left_of(u) };
    let beside = l.position + side * (l.radius + p.pass_gap);
    let beyond = beside + u * (l.radius + p.pass_gap + 0.4 * p.min_length);
    let pts = path::resample(&path::catmull_rom(&[from, beside, beyond], p.step), p.step);
    let len = path::length(&pts);
    if len < p.min_length || len > p.max_length || !path_is_clear(arena, p, &pts) {
        return None;
    }
    let kind = if keep_left {
        SegmentKind::PassLeft
    } else {
        SegmentKind::PassRight
    };
    let (turn, in_view) = turn_to(from, heading, l.position);
    let a = phrase(arena, l, rng);
    Some(Segment {
        kind,
        text: sentence(kind, turn, in_view, &a, "", rng),
        landmarks: vec![l.object_id],
        path: pts,
    })
}

fn between(
    arena: &Arena,
    p: &GeneratorParams,
    from: DVec2,
    heading: Option<f64>,
    a: &Landmark,
    b: &Landmark,
    rng: &mut SimRng,
) -> Option<Segment> {
    let ab = b.position - a.position;
    let gap = ab.length() - a.radius - b.radius;
    if gap < 2.0 * p.clearance + 0.1 * p.min_length {
        return None;
    }
    // The gap's centre, measured between the footprint edges.
    let dir_ab = ab / ab.length();
    let mid = a.position + dir_ab * (a.radius + 0.5 * gap);
    let mut n = left_of(dir_ab);
    if n.dot(mid - from) < 0.0 {
        n = -n;
    }
    if (mid - from).length() < 0.5 * p.min_length {
        return None;
    }
    let before = mid - n * (0.5 * p.min_length);
    let after = mid + n * (0.6 * p.min_length);
    let pts = path::resample(
        &path::catmull_rom(&[from, before, mid, after], p.step),
        p.step,
    );
    let len = path::length(&pts);
    if len < p.min_length || len > p.max_length || !path_is_clear(arena, p, &pts) {
        return None;
    }
    let (turn, in_view) = turn_to(from, heading, mid);
    let (pa, pb) = (phrase(arena, a, rng), phrase(arena, b, rng));
    Some(Segment {
        kind: SegmentKind::Between,
        text: sentence(SegmentKind::Between, turn, in_view, &pa, &pb, rng),
        landmarks: vec![a.object_id, b.object_id],
        path: pts,
    })
}

fn around(
    arena: &Arena,
    p: &GeneratorParams,
    from: DVec2,
    heading: Option<f64>,
    l: &Landmark,
    keep_left: bool,
    rng: &mut SimRng,
) -> Option<Segment> {
    let r = l.radius + p.around_gap;
    let rel = from - l.position;
    let d = rel.length();
    if d < r + 0.3 * p.min_length {
        return None;
    }
    let theta0 = rel.y.atan2(rel.x);
    let alpha = (r / d).acos();
    // Counter-clockwise (landmark on the left) leaves from the tangent point at theta0 + alpha
    // and sweeps to the far side, theta0 + pi.
    let (start_angle, sweep) = if keep_left {
        (theta0 + alpha, std::f64::consts::PI - alpha)
    } else {
        (theta0 - alpha, -(std::f64::consts::PI - alpha))
    };
    let tangent = l.position + unit(start_angle) * r;
    let mut pts = path::resample(&[from, tangent], p.step);
    pts.pop();
    pts.extend(arc(l.position, r, start_angle, sweep, p.step));
    let len = path::length(&pts);
    if len < p.min_length || len > p.max_length || !path_is_clear(arena, p, &pts) {
        return None;
    }
    let kind = if keep_left {
        SegmentKind::AroundLeft
    } else {
        SegmentKind::AroundRight
    };
    let (turn, in_view) = turn_to(from, heading, l.position);
    let a = phrase(arena, l, rng);
    Some(Segment {
        kind,
        text: sentence(kind, turn, in_view, &a, "", rng),
        landmarks: vec![l.object_id],
        path: pts,
    })
}

/// One segment starting at `from` with the drone heading `heading` (radians, world frame;
/// `None`: the drone will be turned to face along the segment's path), or `None` when no
/// segment of any kind fits the layout from there. Its words say which way to turn when its
/// target is out of the camera's view.
pub fn generate_segment(
    arena: &Arena,
    p: &GeneratorParams,
    from: DVec2,
    heading: Option<f64>,
    rng: &mut SimRng,
) -> Option<Segment> {
    let mut order: Vec<usize> = (0..arena.landmarks.len()).collect();
    for _ in 0..8 {
        let roll: f64 = rng.random();
        order.shuffle(rng);
        for &i in &order {
            let l = &arena.landmarks[i];
            let seg = if roll < 0.4 {
                towards(arena, p, from, heading, l, rng)
            } else if roll < 0.62 {
                let left = rng.random_bool(0.5);
                pass(arena, p, from, heading, l, left, rng)
            } else if roll < 0.8 {
                let j = order[rng.random_range(0..order.len())];
                if j == i {
                    continue;
                }
                between(arena, p, from, heading, l, &arena.landmarks[j], rng)
            } else {
                let left = rng.random_bool(0.5);
                around(arena, p, from, heading, l, left, rng)
            };
            if seg.is_some() {
                return seg;
            }
        }
    }
    // Fall back to the simplest kind towards any landmark that works.
    order
        .iter()
        .find_map(|&i| towards(arena, p, from, heading, &arena.landmarks[i], rng))
}

/// A paragraph of `segments` segments (1-4) from a random clear start position, facing as
/// the arena's `start_heading` says, or `None` if the layout leaves no room (callers draw
/// another seed or layout).
pub fn generate_instruction(
    arena: &Arena,
    segments: usize,
    rng: &mut SimRng,
) -> Option<Instruction> {
    let p = GeneratorParams::for_arena(arena);
    let size = arena.config.size_m;
    for _ in 0..300 {
        let margin = p.wall_margin + p.clearance;
        let start = DVec2::new(
            rng.random_range(margin..size - margin),
            rng.random_range(margin..size - margin),
        );
        // Room for the turning loop the carrot planner flies when the first target is behind.
        if arena.footprint_clearance(start, None) < 1.5 * p.clearance {
            continue;
        }
        let along = arena.config.start_heading == StartHeading::AlongPath;
        let mut start_yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let mut pos = start;
        let mut heading = (!along).then_some(start_yaw);
        let mut segs: Vec<Segment> = Vec::with_capacity(segments);
        for _ in 0..segments {
            match generate_segment(arena, &p, pos, heading, rng) {
                Some(s) => {
                    pos = s.path.last().copied().unwrap_or(pos);
                    heading = Some(path::end_heading(&s.path));
                    segs.push(s);
                }
                None => break,
            }
        }
        if segs.len() != segments {
            continue;
        }
        let first = path::resample(&segs[0].path, p.step);
        let lead = first.get(first.len().min(4) - 1).copied().unwrap_or(start) - start;
        if along {
            let noise = arena.config.start_heading_noise_deg.to_radians();
            let jitter = if noise > 0.0 {
                rng.random_range(-noise..=noise)
            } else {
                0.0
            };
            start_yaw = wrap_angle(lead.y.atan2(lead.x) + jitter);
        }
        // A drone that starts facing away from its path flies a turning loop first (the carrot
        // planner keeps moving while it turns): demand room for it.
        let turn = wrap_angle(lead.y.atan2(lead.x) - start_yaw).abs();
        let loop_room = p.clearance
            + LOOP_RADIUS * arena.config.landmark_scale * 2.0 * turn / std::f64::consts::PI;
        if arena.footprint_clearance(start, None) < loop_room
            || arena.wall_clearance(start) < p.wall_margin + 0.5 * loop_room
        {
            continue;
        }
        let sentences: Vec<String> = segs.iter().map(|s| s.text.clone()).collect();
        let mut full = Vec::new();
        for s in &segs {
            let skip = usize::from(!full.is_empty());
            full.extend_from_slice(&s.path[skip..]);
        }
        return Some(Instruction {
            text: paragraph(&sentences, rng),
            segments: segs,
            path: full,
            start_yaw,
        });
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;
    use aviary_proto::WorldKind;
    use aviary_proto::world::ArenaConfig;

    fn arena(seed: u64) -> Arena {
        Arena::generate(
            WorldKind::ArenaCage,
            &ArenaConfig::cage(),
            &mut stream(seed, 1),
            seed,
        )
        .expect("arena")
    }

    #[test]
    fn generated_paths_keep_clear_and_texts_name_their_landmarks() {
        let mut kinds = std::collections::BTreeMap::new();
        let mut made = 0;
        for seed in 0..120 {
            let a = arena(seed);
            let p = GeneratorParams::for_arena(&a);
            let Some(ins) = generate_instruction(&a, 1 + (seed as usize % 4), &mut stream(seed, 2))
            else {
                continue;
            };
            made += 1;
            assert!(path_is_clear(&a, &p, &ins.path));
            assert!(ins.text.ends_with('.'));
            for s in &ins.segments {
                *kinds.entry(format!("{:?}", s.kind)).or_insert(0) += 1;
                for id in &s.landmarks {
                    let l = a
                        .landmarks
                        .iter()
                        .find(|l| l.object_id == *id)
                        .expect("landmark");
                    assert!(
                        l.def.phrases.iter().any(|ph| s.text.contains(ph)),
                        "{} lacks a phrase of {}",
                        s.text,
                        l.def.name
                    );
                }
                let len = path::length(&s.path);
                assert!(len >= p.min_length - 1e-9 && len <= p.max_length + 1e-9);
            }
            // Segments chain: each starts where the previous ended.
            for w in ins.segments.windows(2) {
                assert!((w[0].path[w[0].path.len() - 1] - w[1].path[0]).length() < 1e-9);
            }
        }
        assert!(
            made >= 115,
            "only {made} of 120 layouts produced an instruction"
        );
        assert_eq!(kinds.len(), 6, "every kind appears: {kinds:?}");
    }

    fn arena_facing(seed: u64, heading: StartHeading) -> Arena {
        let mut config = ArenaConfig::cage();
        config.start_heading = heading;
        Arena::generate(WorldKind::ArenaCage, &config, &mut stream(seed, 1), seed).expect("arena")
    }

    /// The bearing of the path's lead point (where the start-loop check looks) from the
    /// start yaw.
    fn lead_bearing(ins: &Instruction) -> f64 {
        let first = path::resample(&ins.segments[0].path, 0.04);
        let lead = first[first.len().min(4) - 1] - ins.start();
        wrap_angle(lead.y.atan2(lead.x) - ins.start_yaw)
    }

    #[test]
    fn an_along_path_start_faces_the_first_step_and_a_random_one_says_where_to_turn() {
        let (mut visible_along, mut visible_random, mut n) = (0, 0, 0);
        for seed in 0..100 {
            let a = arena_facing(seed, StartHeading::AlongPath);
            let Some(ins) = generate_instruction(&a, 1, &mut stream(seed, 2)) else {
                continue;
            };
            let noise = a.config.start_heading_noise_deg.to_radians();
            assert!(
                lead_bearing(&ins).abs() <= noise + 1e-9,
                "{}",
                lead_bearing(&ins)
            );
            // Facing along its path, no first sentence needs a turn.
            assert!(!ins.segments[0].text.starts_with("turn"), "{}", ins.text);
            visible_along += usize::from(ins.goal_visible_from_start());
            n += 1;
            let r = arena_facing(seed, StartHeading::Random);
            let Some(ins) = generate_instruction(&r, 1, &mut stream(seed, 2)) else {
                continue;
            };
            visible_random += usize::from(ins.goal_visible_from_start());
            let s = &ins.segments[0];
            let target = match s.kind {
                SegmentKind::Between => {
                    let pos = |id: u32| {
                        r.landmarks
                            .iter()
                            .find(|l| l.object_id == id)
                            .map(|l| l.position)
                            .expect("landmark")
                    };
                    (pos(s.landmarks[0]) + pos(s.landmarks[1])) * 0.5
                }
                _ => {
                    r.landmarks
                        .iter()
                        .find(|l| l.object_id == s.landmarks[0])
                        .expect("landmark")
                        .position
                }
            };
            let d = target - ins.start();
            let bearing = wrap_angle(d.y.atan2(d.x) - ins.start_yaw);
            // The gap's centre and the midpoint differ a little; keep clear of the edge.
            if bearing.abs() > HALF_FOV_RAD + 0.2 {
                let t = &s.text;
                let says_turn = match s.kind {
                    SegmentKind::Towards => {
                        t.contains("turn") || t.contains("left") || t.contains("right")
                    }
                    _ => t.starts_with("turn"),
                };
                assert!(
                    says_turn,
                    "out of view ({bearing:.2} rad) without turn words: {t}"
                );
            }
        }
        assert!(n >= 95, "{n}");
        assert!(visible_along >= 85 * n / 100, "{visible_along} of {n}");
        assert!(visible_random < 60 * n / 100, "{visible_random} of {n}");
    }

    #[test]
    fn around_keeps_the_landmark_on_the_named_side() {
        let a = arena(5);
        let p = GeneratorParams::for_arena(&a);
        let l = &a.landmarks[0];
        let from = DVec2::new(0.4, 0.4);
        let mut rng = stream(1, 9);
        for left in [true, false] {
            let Some(s) = around(&a, &p, from, Some(0.0), l, left, &mut rng) else {
                continue;
            };
            // The cross product of travel direction and direction to the landmark is positive
            // when the landmark is on the left.
            let mid = s.path.len() * 3 / 4;
            let d = s.path[mid + 1] - s.path[mid];
            let to_l = l.position - s.path[mid];
            let cross = d.x * to_l.y - d.y * to_l.x;
            assert_eq!(cross > 0.0, left);
        }
    }
}
