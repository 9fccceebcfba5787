//! The ground map every instruction-following learner draws on: square grids over the
//! world's ground plane, global and egocentric ([`grid`]), and image features and masks
//! projected onto their cells from the drone's camera ([`projection`]). PVN2's maps and
//! few-shot grounding's object-reference maps are both built on them.

pub mod grid;
pub mod projection;
