//! What a landmark is made of: its primitives, phrases and name, shared by the catalogue
//! ([`super::landmarks`]) and the procedural novel objects ([`super::novel_objects`]).

use super::Primitive;

/// A primitive of a catalogue landmark.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartDef {
    /// Shape and dimensions, metres.
    pub shape: Primitive,
    /// Centre of the part relative to the landmark's base centre, metres (x, y, z).
    pub at: [f64; 3],
    /// Linear RGB colour, 0..1.
    pub colour: [f32; 3],
}

/// A catalogue entry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkDef {
    /// Catalogue name (lower-case, hyphenated).
    pub name: &'static str,
    /// Noun phrases that refer to it, each with its article ("the planter").
    pub phrases: &'static [&'static str],
    /// Its primitives.
    pub parts: &'static [PartDef],
}

impl LandmarkDef {
    /// Radius of the footprint around the base centre, metres (at cage scale).
    pub fn footprint_radius(&self) -> f64 {
        self.parts
            .iter()
            .map(|p| {
                let r = p.shape.horizontal_radius();
                (p.at[0] * p.at[0] + p.at[1] * p.at[1]).sqrt() + r
            })
            .fold(0.0, f64::max)
    }

    /// Height of the top above the ground, metres (at cage scale).
    pub fn height(&self) -> f64 {
        self.parts
            .iter()
            .map(|p| p.at[2] + p.shape.half_height())
            .fold(0.0, f64::max)
    }
}

/// A cuboid part (half extents and offset in metres, linear RGB colour).
pub(crate) const fn bx(hx: f64, hy: f64, hz: f64, at: [f64; 3], colour: [f32; 3]) -> PartDef {
    PartDef {
        shape: Primitive::Cuboid {
            half_extents: [hx, hy, hz],
        },
        at,
        colour,
    }
}
/// A cylinder part (dimensions and offset in metres, linear RGB colour).
pub(crate) const fn cyl(radius: f64, half_height: f64, at: [f64; 3], colour: [f32; 3]) -> PartDef {
    PartDef {
        shape: Primitive::Cylinder {
            radius,
            half_height,
        },
        at,
        colour,
    }
}
/// A sphere part (dimensions and offset in metres, linear RGB colour).
pub(crate) const fn ball(radius: f64, at: [f64; 3], colour: [f32; 3]) -> PartDef {
    PartDef {
        shape: Primitive::Sphere { radius },
        at,
        colour,
    }
}
/// A cone part (dimensions and offset in metres, linear RGB colour).
pub(crate) const fn cone(radius: f64, half_height: f64, at: [f64; 3], colour: [f32; 3]) -> PartDef {
    PartDef {
        shape: Primitive::Cone {
            radius,
            half_height,
        },
        at,
        colour,
    }
}
