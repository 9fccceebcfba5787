//! The closed loop: each frame goes through the U-Net (fruit mask), then the ResNet8 (three
//! waypoints from RGB + mask), and the waypoints become the drone's reference (the simulator
//! smooths them into a feasible trajectory for the tracker). The thesis's failsafes override
//! the network: a mask larger than the pre-grasp view -> hover; an empty mask -> stop
//! translating and yaw.

use aviary_proto::{Action, PoseIncrement};
use aviary_sim::episode::vision::BatchImagePolicy;
use aviary_sim::episode::{Command, Episode};
use aviary_sim::render::Frame;
use burn::tensor::Device;

use crate::bins::{BinRanges, LOGITS};
use crate::resnet8::ResNet8;
use crate::unet::UNet;

use super::config::{ClosedLoopConfig, EmptyMaskMode};
use super::sample::{Waypoints, frame_sample, waypoints_of};
use super::teacher_data::fruit_id;
use super::tensors::student_batch;
use crate::tensors::ImageSize;
use crate::tensors::{rgb_batch, to_vec};

/// Time between the predicted waypoints, seconds.
pub const WAYPOINT_PERIOD_S: f64 = 0.5;

/// The trained networks, on an inference device.
#[derive(Debug, Clone)]
pub struct Networks {
    /// The fruit segmenter.
    pub segmenter: UNet,
    /// The waypoint classifier.
    pub student: ResNet8,
    /// Its bin ranges.
    pub bins: BinRanges,
    /// The rendered frame size (the segmenter's input).
    pub size: ImageSize,
    /// The student sees frames pooled by this factor.
    pub factor: usize,
}

/// What the networks made of one frame.
#[derive(Debug, Clone)]
pub struct Perception {
    /// The frame's RGB.
    pub rgb: Vec<u8>,
    /// Its ground-truth fruit mask (for DAgger samples; the policy does not see it).
    pub true_mask: Vec<u8>,
    /// The segmenter's mask, at the frame's size.
    pub mask: Vec<u8>,
    /// The classifier's waypoints (from the segmenter's mask).
    pub waypoints: Waypoints,
}

impl Networks {
    /// Runs both networks on a batch of rendered frames.
    pub fn perceive(
        &self,
        frames: &[Frame],
        fruit: &[Option<u32>],
        cfg: &ClosedLoopConfig,
        device: &Device,
    ) -> Result<Vec<Perception>, crate::LearnError> {
        if frames.is_empty() {
            return Ok(Vec::new());
        }
        let small: Vec<(Vec<u8>, Vec<u8>)> = frames
            .iter()
            .zip(fruit)
            .map(|(f, id)| frame_sample(f, *id))
            .collect();
        let rgbs: Vec<&[u8]> = small.iter().map(|s| s.0.as_slice()).collect();
        let logits = to_vec(self.segmenter.forward(rgb_batch(&rgbs, self.size, device)))?;
        let px = self.size.pixels();
        let cut = mask_logit(cfg.mask_threshold);
        let masks: Vec<Vec<u8>> = logits
            .chunks(px)
            .map(|c| c.iter().map(|&l| u8::from(l > cut)).collect())
            .collect();
        let mrefs: Vec<&[u8]> = masks.iter().map(Vec::as_slice).collect();
        let out = to_vec(self.student.forward(student_batch(
            &rgbs,
            &mrefs,
            self.size,
            self.factor,
            device,
        )))?;
        Ok(small
            .into_iter()
            .zip(masks)
            .zip(out.chunks(LOGITS))
            .map(|(((rgb, true_mask), mask), logits)| {
                let incs = self
                    .bins
                    .decode_logits_local_mean(logits, cfg.decode_window);
                let waypoints = incs.and_then(|i| waypoints_of(&i)).unwrap_or([[0.0; 6]; 3]);
                Perception {
                    rgb,
                    true_mask,
                    mask,
                    waypoints,
                }
            })
            .collect())
    }
}

/// The segmenter's logit at a fruit probability `p` (0 < p < 1): pixels above it count as
/// fruit.
pub fn mask_logit(p: f64) -> f32 {
    let p = p.clamp(1e-6, 1.0 - 1e-6);
    (p / (1.0 - p)).ln() as f32
}

/// Which rule chose a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// The network's waypoints.
    Network,
    /// Mask too large: hover.
    Hover,
    /// Mask empty: yaw in place.
    Search,
    /// Mask empty for no longer than the grace period: the last network waypoints again.
    Hold,
}

/// The failsafe logic for one frame, given the mask's pixel count and whether the fruit was
/// seen earlier in the episode.
pub fn decide(
    cfg: &ClosedLoopConfig,
    mask_pixels: usize,
    pixels: usize,
    seen_before: bool,
) -> Decision {
    if mask_pixels as f64 > cfg.max_mask_fraction * pixels as f64 {
        return Decision::Hover;
    }
    let empty = mask_pixels < cfg.min_mask_pixels.max(1);
    match (empty, cfg.empty_mask) {
        (true, EmptyMaskMode::Always) => Decision::Search,
        (true, EmptyMaskMode::AfterSeen) if seen_before => Decision::Search,
        _ => Decision::Network,
    }
}

/// Whether the network's output is what flies for a sample with this mask (judged on the
/// exact mask), given whether the fruit was seen before: samples the failsafes would
/// override teach the network nothing it uses, and "seen but not in view now" samples carry
/// labels no single frame can explain (where the teacher remembers the fruit), so training
/// leaves them out.
pub fn network_acts(cfg: &ClosedLoopConfig, mask: &[u8], seen: bool) -> bool {
    let n = mask.iter().filter(|&&m| m != 0).count();
    decide(cfg, n, mask.len(), seen && n == 0) == Decision::Network
}

/// Turns the first `grace` frames of an empty-mask search (`empty_run` counts the mask's
/// consecutive empty frames, this one included) into holds of the network's last waypoints,
/// where there are any (`have_waypoints`).
pub fn hold_through_dropouts(
    decision: Decision,
    empty_run: usize,
    grace: usize,
    have_waypoints: bool,
) -> Decision {
    if decision == Decision::Search && empty_run <= grace && have_waypoints {
        Decision::Hold
    } else {
        decision
    }
}

/// The command of a decision. The empty-mask search yaws towards `side` (+1: left, -1:
/// right): the side of the image where the fruit was last seen, so that turning in place
/// brings it back instead of sweeping the long way round.
pub fn command(
    decision: Decision,
    waypoints: &Waypoints,
    cfg: &ClosedLoopConfig,
    side: f64,
) -> Command {
    match decision {
        Decision::Network | Decision::Hold => Command::Action(Action::Waypoints {
            increments: super::sample::increments_of(waypoints).to_vec(),
            period_s: WAYPOINT_PERIOD_S,
        }),
        Decision::Hover if cfg.close_backoff_m > 0.0 => Command::Action(Action::Waypoints {
            increments: vec![PoseIncrement {
                dx: -cfg.close_backoff_m,
                ..PoseIncrement::default()
            }],
            period_s: WAYPOINT_PERIOD_S,
        }),
        Decision::Hover => Command::Action(Action::Hover),
        Decision::Search => Command::Action(Action::Waypoints {
            increments: vec![PoseIncrement {
                // `0.0 - b`, not `-b`: no search logs a negative zero.
                dx: 0.0 - cfg.search_backoff_m,
                dyaw: side.signum() * cfg.search_yaw_deg.to_radians(),
                ..PoseIncrement::default()
            }],
            period_s: WAYPOINT_PERIOD_S,
        }),
    }
}

/// Which half of the image a mask's centroid lies in: +1 left, -1 right; `None` when empty.
pub fn mask_side(mask: &[u8], width: usize) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for (k, _) in mask.iter().enumerate().filter(|(_, m)| **m != 0) {
        sum += (k % width.max(1)) as f64 + 0.5;
        n += 1;
    }
    (n > 0).then(|| {
        if sum / n as f64 <= 0.5 * width as f64 {
            1.0
        } else {
            -1.0
        }
    })
}

/// The student flying a batch of episodes.
pub struct StudentPolicy {
    /// The networks.
    pub nets: Networks,
    cfg: ClosedLoopConfig,
    device: Device,
    seen: Vec<bool>,
    /// Side of the image (+1 left, -1 right) where each episode's fruit was last seen.
    last_side: Vec<f64>,
    /// Yaw turned by each episode's empty-mask search since the fruit last showed, and the
    /// heading of its previous frame, radians.
    searched: Vec<(f64, Option<f64>)>,
    /// Consecutive frames each episode's mask has been empty.
    empty_run: Vec<usize>,
    /// Each episode's latest network waypoints since its last search (what a hold flies).
    last_waypoints: Vec<Option<Waypoints>>,
    /// Perceptions of the latest batch, in the order of its episodes.
    pub last: Vec<Perception>,
    /// Decisions of the latest batch.
    pub decisions: Vec<Decision>,
    /// Errors raised inside `act_batch` (the trait cannot return them).
    pub error: Option<crate::LearnError>,
}

impl StudentPolicy {
    /// A policy for `episodes` episodes.
    pub fn new(nets: Networks, cfg: ClosedLoopConfig, device: Device, episodes: usize) -> Self {
        Self {
            nets,
            cfg,
            device,
            seen: vec![false; episodes],
            last_side: vec![1.0; episodes],
            searched: vec![(0.0, None); episodes],
            empty_run: vec![0; episodes],
            last_waypoints: vec![None; episodes],
            last: Vec::new(),
            decisions: Vec::new(),
            error: None,
        }
    }
}

/// Counts the yaw of an episode's empty-mask search (its mask has `pixels` pixels, its
/// heading is `yaw`; `searched` is the yaw turned so far and the previous heading) and
/// forgets the sighting (`seen`) once the search has turned `search_give_up_deg` without the
/// fruit showing.
fn give_up_search(
    cfg: &ClosedLoopConfig,
    searched: &mut (f64, Option<f64>),
    seen: &mut bool,
    pixels: usize,
    yaw: f64,
) {
    let (turned, previous) = searched;
    if !(*seen && pixels < cfg.min_mask_pixels.max(1)) {
        *turned = 0.0;
        *previous = None;
        return;
    }
    if let Some(p) = *previous {
        *turned += aviary_sim::math::wrap_angle(yaw - p).abs();
    }
    *previous = Some(yaw);
    let limit = cfg.search_give_up_deg.to_radians();
    if limit > 0.0 && *turned >= limit {
        *seen = false;
        *turned = 0.0;
        *previous = None;
    }
}

impl BatchImagePolicy for StudentPolicy {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        let fruit: Vec<Option<u32>> = episodes.iter().map(|e| fruit_id(e)).collect();
        let px = self.nets.size.pixels();
        match self.nets.perceive(frames, &fruit, &self.cfg, &self.device) {
            Ok(p) => self.last = p,
            Err(e) => {
                self.error = Some(e);
                self.last.clear();
                self.decisions.clear();
                return ids.iter().map(|_| Command::Action(Action::Hover)).collect();
            }
        }
        self.decisions.clear();
        let mut out = Vec::with_capacity(ids.len());
        for ((&i, p), ep) in ids.iter().zip(&self.last).zip(episodes) {
            let n = p.mask.iter().filter(|&&m| m != 0).count();
            give_up_search(
                &self.cfg,
                &mut self.searched[i],
                &mut self.seen[i],
                n,
                ep.pose().yaw,
            );
            let empty = n < self.cfg.min_mask_pixels.max(1);
            self.empty_run[i] = if empty { self.empty_run[i] + 1 } else { 0 };
            let d = hold_through_dropouts(
                decide(&self.cfg, n, px, self.seen[i]),
                self.empty_run[i],
                self.cfg.empty_mask_grace_frames,
                self.last_waypoints[i].is_some(),
            );
            let waypoints = match d {
                Decision::Network => {
                    self.last_waypoints[i] = Some(p.waypoints);
                    p.waypoints
                }
                Decision::Hold => self.last_waypoints[i].unwrap_or(p.waypoints),
                Decision::Search => {
                    self.last_waypoints[i] = None;
                    p.waypoints
                }
                Decision::Hover => p.waypoints,
            };
            if !empty {
                self.seen[i] = true;
                if let Some(side) = mask_side(&p.mask, self.nets.size.width) {
                    self.last_side[i] = side;
                }
            }
            self.decisions.push(d);
            out.push(command(d, &waypoints, &self.cfg, self.last_side[i]));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failsafes_follow_the_mask() {
        let cfg = ClosedLoopConfig::default();
        let px = 64 * 48;
        assert_eq!(decide(&cfg, 10, px, false), Decision::Network);
        assert_eq!(decide(&cfg, px / 10, px, true), Decision::Hover);
        // Empty before the fruit was ever seen: the learned search flies.
        assert_eq!(decide(&cfg, 0, px, false), Decision::Network);
        assert_eq!(decide(&cfg, 0, px, true), Decision::Search);
        // Fewer than `min_mask_pixels` (3) is empty too.
        assert_eq!(decide(&cfg, 2, px, true), Decision::Search);
        assert_eq!(decide(&cfg, 3, px, true), Decision::Network);
        let always = ClosedLoopConfig {
            empty_mask: EmptyMaskMode::Always,
            ..cfg.clone()
        };
        assert_eq!(decide(&always, 0, px, false), Decision::Search);
        let never = ClosedLoopConfig {
            empty_mask: EmptyMaskMode::Never,
            ..cfg
        };
        assert_eq!(decide(&never, 0, px, true), Decision::Network);
    }

    #[test]
    fn the_search_command_yaws_without_translating() {
        let cfg = ClosedLoopConfig::default();
        let Command::Action(Action::Waypoints { increments, .. }) =
            command(Decision::Search, &[[0.0; 6]; 3], &cfg, -1.0)
        else {
            panic!("not waypoints")
        };
        assert_eq!(increments.len(), 1);
        let i = increments[0];
        assert_eq!((i.dx, i.dy, i.dz), (0.0, 0.0, 0.0));
        assert!(i.dx.is_sign_positive());
        // Towards the right, where the fruit was last seen.
        assert!((i.dyaw + 10f64.to_radians()).abs() < 1e-12);
        let backing = ClosedLoopConfig {
            search_backoff_m: 0.05,
            ..cfg
        };
        let Command::Action(Action::Waypoints { increments, .. }) =
            command(Decision::Search, &[[0.0; 6]; 3], &backing, 1.0)
        else {
            panic!("not waypoints")
        };
        assert_eq!((increments[0].dx, increments[0].dy), (-0.05, 0.0));
        assert!(increments[0].dyaw > 0.0);
    }

    #[test]
    fn the_search_gives_up_after_turning_its_limit() {
        let cfg = ClosedLoopConfig {
            search_give_up_deg: 90.0,
            ..ClosedLoopConfig::default()
        };
        let (mut searched, mut seen) = ((0.0, None), true);
        let mut step = |pixels: usize, deg: f64, seen: &mut bool| {
            give_up_search(&cfg, &mut searched, seen, pixels, deg.to_radians());
        };
        // 8 frames of 10 degrees: still searching; the fruit showing resets the count.
        for k in 0..9 {
            step(0, f64::from(k) * 10.0, &mut seen);
        }
        assert!(seen, "80 degrees turned");
        step(5, 0.0, &mut seen);
        for k in 0..9 {
            step(0, -f64::from(k) * 10.0, &mut seen);
        }
        assert!(seen, "the count restarted when the fruit showed");
        step(0, -90.0, &mut seen);
        assert!(!seen, "gave up at 90 degrees");
        // Headings wrap: 350 -> 10 degrees is 20 degrees turned, not 340.
        let (mut searched, mut seen) = ((0.0, None), true);
        for deg in [350.0, 10.0] {
            give_up_search(&cfg, &mut searched, &mut seen, 0, f64::to_radians(deg));
        }
        assert!((searched.0 - 20f64.to_radians()).abs() < 1e-9 && seen);
        let never = ClosedLoopConfig::default();
        for k in 0..100 {
            give_up_search(&never, &mut searched, &mut seen, 0, f64::from(k));
        }
        assert!(seen, "0 never gives up");
    }

    #[test]
    fn the_mask_threshold_is_a_probability() {
        assert_eq!(mask_logit(0.5), 0.0);
        assert!((mask_logit(0.25) - (1.0f32 / 3.0).ln()).abs() < 1e-6);
        assert!(mask_logit(0.1) < mask_logit(0.2));
    }

    #[test]
    fn short_dropouts_hold_the_last_waypoints() {
        let hold = |run, grace, have| hold_through_dropouts(Decision::Search, run, grace, have);
        assert_eq!(
            hold(1, 0, true),
            Decision::Search,
            "no grace: the thesis's rule"
        );
        assert_eq!(hold(1, 3, true), Decision::Hold);
        assert_eq!(hold(3, 3, true), Decision::Hold);
        assert_eq!(hold(4, 3, true), Decision::Search, "the grace is over");
        assert_eq!(hold(1, 3, false), Decision::Search, "nothing to hold");
        for d in [Decision::Network, Decision::Hover] {
            assert_eq!(hold_through_dropouts(d, 1, 3, true), d);
        }
    }

    #[test]
    fn too_close_hovers_or_backs_away() {
        let hover = ClosedLoopConfig {
            close_backoff_m: 0.0,
            ..ClosedLoopConfig::default()
        };
        let c = command(Decision::Hover, &[[0.0; 6]; 3], &hover, 1.0);
        assert!(matches!(c, Command::Action(Action::Hover)));
        let back = ClosedLoopConfig {
            close_backoff_m: 0.1,
            ..hover
        };
        let Command::Action(Action::Waypoints { increments, .. }) =
            command(Decision::Hover, &[[0.0; 6]; 3], &back, 1.0)
        else {
            panic!("not waypoints")
        };
        assert_eq!(increments.len(), 1);
        assert!((increments[0].dx + 0.1).abs() < 1e-12);
        assert_eq!(
            (increments[0].dy, increments[0].dz, increments[0].dyaw),
            (0.0, 0.0, 0.0)
        );
    }

    #[test]
    fn the_mask_side_is_the_half_holding_its_centroid() {
        let (w, h) = (8, 2);
        let mut mask = vec![0u8; w * h];
        assert_eq!(mask_side(&mask, w), None);
        mask[1] = 1;
        mask[w + 2] = 1;
        assert_eq!(mask_side(&mask, w), Some(1.0));
        mask[7] = 1;
        mask[w + 6] = 1;
        mask[w + 7] = 1;
        assert_eq!(mask_side(&mask, w), Some(-1.0));
    }
}
