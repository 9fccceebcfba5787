//! `pvn2-supervised` jobs: the PVN2 learner (`aviary train pvn2`) in the job's directory, so a
//! restarted job resumes from its checkpoints. Streams its stages, Stage 1's losses and EMD,
//! Stage 2's loss and the evaluation as metrics; logs a few evaluation episodes with the
//! predicted visitation distributions as map layers (`/pvn/visitation`, `/pvn/goal`). Jobs
//! trained by SuReAL (`pvn2-sureal`) also log rollouts with Stage 2 sampling as in training,
//! with each decision's reward by component (`/rl/reward`) and value estimate (`/rl/value`);
//! few-shot jobs (`"grounding": "few-shot"`) add the grounding map (`/grounding/map`).

use std::sync::atomic::Ordering;

use aviary_learners::pipeline::Progress;
use aviary_learners::pvn::config::Pvn2Method;
use aviary_learners::pvn::eval::EvalReport;
use aviary_learners::pvn::policy::VisitationTrace;
use aviary_learners::runs::pvn2::{load_networks, record_student_episodes, train_pvn2_from};
use aviary_learners::sureal::rollout::{RlEpisode, record_rl_episodes};

use super::episode_logging::finish_training_job;
use super::hub::JobContext;
use super::job_configs::pvn2_config;
use super::job_error::JobError;
use super::progress::JobProgress;
use crate::episode_log::{JsonSeries, LogExtras, MapLayer};

/// Evaluation episodes logged with their maps at the end of a job.
const LOGGED_EPISODES: usize = 4;

/// SuReAL rollouts (sampled actions) logged with their rewards at the end of a SuReAL job.
const LOGGED_ROLLOUTS: usize = 2;

/// The reward and value channels of one rollout: a message per decision.
fn rl_series(rollout: &RlEpisode) -> Vec<JsonSeries> {
    let reward = rollout
        .steps
        .iter()
        .map(|s| (s.t, serde_json::to_value(s.reward).unwrap_or_default()))
        .collect();
    let value = rollout
        .steps
        .iter()
        .map(|s| {
            let v = serde_json::json!({
                "value": s.value,
                "log_prob": s.log_prob,
                "action": {"v": s.action[0], "w": s.action[1], "stop": s.action[2]},
            });
            (s.t, v)
        })
        .collect();
    vec![
        JsonSeries {
            topic: "/rl/reward",
            frames: reward,
        },
        JsonSeries {
            topic: "/rl/value",
            frames: value,
        },
    ]
}

/// The layers of one flight's trace: the two distributions, and a few-shot policy's
/// grounding map (`/grounding/map`).
fn layers(trace: &VisitationTrace) -> Vec<MapLayer> {
    let layer = |topic, colour, pick: &dyn Fn(usize) -> Vec<f32>| MapLayer {
        topic,
        cells: trace.cells,
        origin: trace.origin,
        cell_m: trace.side_m / trace.cells.max(1) as f64,
        colour,
        frames: (0..trace.steps.len())
            .map(|k| (trace.steps[k].t, pick(k)))
            .collect(),
    };
    let mut out = vec![
        layer("/pvn/visitation", [255, 120, 0], &|k| {
            trace.steps[k].trajectory.clone()
        }),
        layer("/pvn/goal", [0, 110, 255], &|k| trace.steps[k].goal.clone()),
    ];
    if trace.steps.iter().any(|s| s.grounding.is_some()) {
        out.push(layer("/grounding/map", [255, 60, 0], &|k| {
            trace.steps[k].grounding.clone().unwrap_or_default()
        }));
    }
    out
}

fn eval_metrics(progress: &mut JobProgress<'_>, prefix: &str, r: &EvalReport, step: u64) {
    let mut m = vec![
        ("success_rate", r.all.success_rate),
        ("emd_m", r.all.emd_m),
        ("nemd", r.all.nemd),
        ("semd", r.all.semd),
        ("stop_distance_median_m", r.all.stop_distance_median_m),
        ("success_goal_visible", r.goal_visible.success_rate),
        ("success_goal_not_visible", r.goal_not_visible.success_rate),
    ];
    let segs: Vec<(String, f64)> = r
        .by_segments
        .iter()
        .map(|(k, g)| (format!("success_{k}_segment"), g.success_rate))
        .collect();
    m.extend(segs.iter().map(|(k, v)| (k.as_str(), *v)));
    for (name, v) in m {
        progress.metric(&format!("{prefix}/{name}"), step, v);
    }
}

/// Runs the job of `ctx`.
pub fn run(ctx: &JobContext) -> Result<(), JobError> {
    let cfg = pvn2_config(&ctx.job.spec)?;
    let (device, label) = aviary_learners::device::select(None)?;
    ctx.log(format!("learner device {label}"));
    let mut progress = JobProgress::new(ctx, 0);
    let run_dir = ctx.dir.join("run");
    // A job that continues from another one takes over that job's run directory's flights
    // and Stage 1 (hard links and copies: deleting the other job later loses nothing here).
    let start = ctx
        .job
        .spec
        .start_from
        .as_ref()
        .map(|id| ctx.hub.job_dir(id).join("run"));
    let report = train_pvn2_from(&cfg, &run_dir, start.as_deref(), &device, &mut progress)?;
    let step = report.stage1.steps;
    eval_metrics(&mut progress, "eval", &report.eval, step);
    for r in [report.oracle.as_ref(), report.baseline.as_ref()]
        .into_iter()
        .flatten()
    {
        eval_metrics(&mut progress, &r.policy, r, step);
    }
    ctx.hub
        .episodes
        .fetch_add(report.eval.all.episodes as u64, Ordering::Relaxed);
    let plain = aviary_learners::device::Device::flex();
    let (_, nets) = load_networks(&run_dir, &plain)?;
    let flown = record_student_episodes(&cfg, &nets, LOGGED_EPISODES, &plain)?;
    let mut logged: Vec<_> = flown
        .into_iter()
        .map(|(rec, trace)| {
            let extras = LogExtras {
                layers: layers(&trace),
                ..LogExtras::default()
            };
            (rec, extras)
        })
        .collect();
    if cfg.method == Pvn2Method::Sureal {
        for (rec, rollout) in record_rl_episodes(&cfg, &nets, LOGGED_ROLLOUTS, &plain)? {
            let extras = LogExtras {
                series: rl_series(&rollout),
                ..LogExtras::default()
            };
            logged.push((rec, extras));
        }
    }
    finish_training_job(ctx, &logged, &cfg.vision, &report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use aviary_learners::pvn::policy::VisitationFrame;

    fn trace(grounding: Option<Vec<f32>>) -> VisitationTrace {
        VisitationTrace {
            cells: 2,
            origin: [0.0, 0.0],
            side_m: 4.0,
            steps: vec![VisitationFrame {
                t: 0.5,
                trajectory: vec![0.25; 4],
                goal: vec![0.25; 4],
                outside: [0.0, 0.0],
                grounding,
            }],
        }
    }

    #[test]
    fn a_few_shot_trace_adds_the_grounding_map_layer() {
        let plain = layers(&trace(None));
        let topics: Vec<_> = plain.iter().map(|l| l.topic).collect();
        assert_eq!(topics, ["/pvn/visitation", "/pvn/goal"]);
        let few_shot = layers(&trace(Some(vec![0.0, 0.9, 0.0, 0.0])));
        let map = few_shot.iter().find(|l| l.topic == "/grounding/map");
        let map = map.map(|l| (l.cells, l.cell_m, l.frames.clone()));
        assert_eq!(map, Some((2, 2.0, vec![(0.5, vec![0.0, 0.9, 0.0, 0.0])])));
    }
}
