//! Evaluation metrics: drif's path metrics (success, EMD, nEMD, SEMD, stop distance) and the
//! thesis's orchard metrics (success by scenario and occlusion bin, pose and waypoint errors).

pub mod emd;
pub mod navigation;
pub mod orchard;
pub mod transport;

pub use emd::{earth_movers_distance, path_emd};
pub use navigation::{episode_metrics, score_paths, summarise};
