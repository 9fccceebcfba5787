//! Instruction sets on disk (JSON), so real or crowdsourced instructions can be flown:
//!
//! ```json
//! {"instructions": [{"world": "arena-cage",
//!                    "layout": [{"name": "planter", "position": [1.2, 3.4], "yaw": 0.0}],
//!                    "text": "go straight and stop before reaching the planter",
//!                    "path": [[0.5, 0.5], [1.0, 2.9]],
//!                    "start_yaw": 1.1}]}
//! ```
//!
//! `start_yaw` is optional (the direction of the path's first span when absent); `segments`
//! optionally splits the paragraph as `[{"text": ..., "path": ...}]`.

use serde::{Deserialize, Serialize};

use aviary_proto::world::ArenaConfig;
use aviary_proto::{FieldError, WorldKind};

use crate::error::SimError;
use crate::math::DVec2;
use crate::world::arena::{Arena, PlacedLandmark};

use super::Instruction;

/// One segment of a stored instruction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SegmentRecord {
    /// The sentence.
    #[schema(min_length = 1)]
    pub text: String,
    /// Its ground-truth path, `[x, y]` metres in world ENU, inside the arena.
    #[schema(min_items = 2)]
    pub path: Vec<[f64; 2]>,
}

/// A stored instruction: the layout it was written for, its text and ground-truth path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InstructionRecord {
    /// The arena family (`arena-cage` or `arena-large`), which sets its size and limits.
    pub world: WorldKind,
    /// Landmark placements (catalogue names, positions inside the arena).
    pub layout: Vec<PlacedLandmark>,
    /// The paragraph.
    #[schema(min_length = 1)]
    pub text: String,
    /// Ground-truth path, `[x, y]` metres in world ENU, inside the arena; starts at the
    /// drone's start position.
    #[schema(min_items = 2)]
    pub path: Vec<[f64; 2]>,
    /// Start heading, radians.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_yaw: Option<f64>,
    /// Optional split into segments.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub segments: Vec<SegmentRecord>,
}

/// A file of instructions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InstructionSet {
    /// The instructions.
    #[schema(min_items = 1)]
    pub instructions: Vec<InstructionRecord>,
}

fn check_path(field: &str, path: &[[f64; 2]], size: f64) -> Result<(), FieldError> {
    if path.len() < 2 {
        return Err(FieldError::new(field, "needs at least two points"));
    }
    for (i, p) in path.iter().enumerate() {
        if !(p[0].is_finite() && p[1].is_finite())
            || p[0] < 0.0
            || p[1] < 0.0
            || p[0] > size
            || p[1] > size
        {
            return Err(FieldError::new(
                format!("{field}[{i}]"),
                format!("point {p:?} is not inside the {size} m arena"),
            ));
        }
    }
    Ok(())
}

impl InstructionSet {
    /// Parses and validates a set from JSON text.
    pub fn from_json(text: &str) -> Result<Self, SimError> {
        let set: InstructionSet = serde_json::from_str(text)
            .map_err(|e| FieldError::new("instructions", e.to_string()))?;
        set.validate()?;
        Ok(set)
    }

    /// Checks what the types do not: each instruction's world is an arena, its paths have
    /// two points or more inside it, its text is not blank, its start heading is finite, and
    /// its layout builds (catalogue names, positions inside the arena). Errors name the
    /// field (`instructions[3].path[7]`, `instructions[0].layout[2].name`).
    pub fn validate(&self) -> Result<(), FieldError> {
        for (i, r) in self.instructions.iter().enumerate() {
            let config = r
                .arena_config()
                .map_err(|e| FieldError::new(format!("instructions[{i}].world"), e.problem))?;
            check_path(&format!("instructions[{i}].path"), &r.path, config.size_m)?;
            for (j, s) in r.segments.iter().enumerate() {
                check_path(
                    &format!("instructions[{i}].segments[{j}].path"),
                    &s.path,
                    config.size_m,
                )?;
            }
            if r.text.trim().is_empty() {
                return Err(FieldError::new(
                    format!("instructions[{i}].text"),
                    "is empty",
                ));
            }
            if let Some(y) = r.start_yaw
                && !y.is_finite()
            {
                return Err(FieldError::new(
                    format!("instructions[{i}].start_yaw"),
                    "must be finite",
                ));
            }
            match r.arena() {
                Ok(_) => {}
                Err(SimError::Invalid(f)) => {
                    // The arena names its placements `landmarks[k]`; the record calls them
                    // its layout.
                    let field = f.field.replacen("landmarks", "layout", 1);
                    return Err(FieldError::new(
                        format!("instructions[{i}].{field}"),
                        f.problem,
                    ));
                }
                Err(other) => {
                    return Err(FieldError::new(
                        format!("instructions[{i}].layout"),
                        other.to_string(),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Reads and validates a set from a file.
    pub fn load(path: &std::path::Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_json(&text)
    }

    /// Serialises to pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }
}

impl InstructionRecord {
    /// The preset parameters of the record's world.
    pub fn arena_config(&self) -> Result<ArenaConfig, FieldError> {
        match self.world {
            WorldKind::ArenaCage => Ok(ArenaConfig::cage()),
            WorldKind::ArenaLarge => Ok(ArenaConfig::large()),
            WorldKind::Orchard => Err(FieldError::new("world", "instructions need an arena world")),
        }
    }

    /// Builds the record's arena.
    pub fn arena(&self) -> Result<Arena, SimError> {
        let config = self.arena_config()?;
        Arena::from_placements(self.world, &config, &self.layout)
    }

    /// The record as an [`Instruction`] (segments as stored, or one segment for the whole).
    pub fn instruction(&self) -> Instruction {
        let path: Vec<DVec2> = self.path.iter().map(|p| DVec2::from_array(*p)).collect();
        let start_yaw = self.start_yaw.unwrap_or_else(|| {
            let d = path.get(1).copied().unwrap_or_default()
                - path.first().copied().unwrap_or_default();
            d.y.atan2(d.x)
        });
        Instruction {
            text: self.text.clone(),
            segments: Vec::new(),
            path,
            start_yaw,
        }
    }

    /// A record of a generated instruction in `arena`.
    pub fn from_instruction(world: WorldKind, arena: &Arena, ins: &Instruction) -> Self {
        let to_arr = |p: &Vec<DVec2>| p.iter().map(|q| q.to_array()).collect::<Vec<_>>();
        Self {
            world,
            layout: arena.placements(),
            text: ins.text.clone(),
            path: to_arr(&ins.path),
            start_yaw: Some(ins.start_yaw),
            segments: ins
                .segments
                .iter()
                .map(|s| SegmentRecord {
                    text: s.text.clone(),
                    path: to_arr(&s.path),
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::instructions::generate_instruction;
    use crate::rng::stream;

    #[test]
    fn generated_sets_round_trip_through_json() {
        let config = ArenaConfig::cage();
        let mut set = InstructionSet::default();
        for seed in 0..20 {
            let a = Arena::generate(WorldKind::ArenaCage, &config, &mut stream(seed, 1), seed)
                .expect("arena");
            // Crowded layouts may leave no room; episodes redraw those.
            if let Some(ins) = generate_instruction(&a, 2, &mut stream(seed, 2)) {
                set.instructions.push(InstructionRecord::from_instruction(
                    WorldKind::ArenaCage,
                    &a,
                    &ins,
                ));
            }
        }
        assert!(set.instructions.len() >= 15);
        let back = InstructionSet::from_json(&set.to_json()).expect("parse");
        assert!(back == set, "the set changed in a JSON round trip");
        let arena = back.instructions[0].arena().expect("arena");
        assert_eq!(arena.placements(), set.instructions[0].layout);
    }

    #[test]
    fn bad_files_name_the_field() {
        let bad = r#"{"instructions": [{"world": "arena-cage", "layout": [], "text": "go", "path": [[1, 1], [9, 1]]}]}"#;
        let err = InstructionSet::from_json(bad)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("instructions[0].path[1]"), "{err}");
        let bad = r#"{"instructions": [{"world": "orchard", "layout": [], "text": "go", "path": [[1, 1], [2, 1]]}]}"#;
        let err = InstructionSet::from_json(bad)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("instructions[0].world"), "{err}");
    }
}
