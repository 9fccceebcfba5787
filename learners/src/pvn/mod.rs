//! PVN2 (Blukis et al. 2019; `../shared/REFERENCE.md` A and A2): the instruction-following
//! policy that first predicts where it will go (visitation distributions over a map) and only
//! then how to fly there. This module holds the task, one concept per file (its whole
//! training run, which SuReAL joins, is `crate::runs::pvn2`; its grids, projection and
//! sentence encoder are shared infrastructure: [`crate::ground_map`], [`crate::text`]):
//! - [`auxiliary`]: Stage 1's auxiliary objectives (grounding map, landmark classes,
//!   mentioned landmarks) and the grounding map's language gate;
//! - [`baseline`]: drif's instruction-blind AVERAGE baseline (the mean action sequence);
//! - [`config`]: the training configuration (`aviary train pvn2 --config`), with its SuReAL
//!   section in [`sureal_config`];
//! - [`control`]: Stage 2, the control network (actions from visitation distributions);
//! - [`episode_geometry`]: where each frame looks and how the maps line up with the drone;
//! - [`eval`]: closed-loop evaluation with drif's metrics, by goal visibility and segments;
//! - [`feature_net`]: the per-frame image features (drif's ResNet13S);
//! - [`few_shot`]: few-shot perception: grounded reference masks and the context-grounding
//!   map in place of image features;
//! - [`few_shot_run`]: a few-shot run's grounding networks, database and grounded flights;
//! - [`policy`]: PVN2 flying rendered episodes in closed loop (and recording its maps);
//! - [`integrator`]: the leaky integrator that accumulates projected features over a flight;
//! - [`live_flight`]: one flight watched decision by decision (the server's live flights),
//!   built and flown as an evaluation's;
//! - [`labels`]: visitation labels from ground-truth paths, masked by what has been observed;
//! - [`oracle_data`]: carrot-planner flights recorded frame by frame, as safetensors shards;
//! - [`start_from`]: continuing from another run's oracle flights and Stage 1 checkpoint;
//! - [`stage1`]: the assembled Stage 1 (features, maps, LingUNet) and its training step;
//!   [`stage1_config`]: its sizes and loss weights;
//! - [`stage2_dagger`]: Stage 2 flying on ground-truth maps, relabelled by the oracle
//!   (DAgger);
//! - [`visitation`]: distributions over cells plus the outside outcome, and their loss.
//!
//! The instruction-conditioned network itself is [`crate::lingunet`].

pub mod auxiliary;
pub mod baseline;
pub mod config;
pub mod control;
pub mod episode_geometry;
pub mod eval;
pub mod feature_net;
pub mod few_shot;
pub mod few_shot_run;
pub mod integrator;
pub mod labels;
pub mod live_flight;
pub mod oracle_data;
pub mod policy;
pub mod stage1;
pub mod stage1_config;
pub mod stage2_dagger;
pub mod start_from;
pub mod sureal_config;
pub mod visitation;
