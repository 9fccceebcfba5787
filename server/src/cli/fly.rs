//! `aviary fly --job ID --instruction TEXT [--layout-seed N] [--out flight.mcap]`: flies a
//! finished PVN2 job's policy live on a running server (`POST /v1/flights`), prints one line
//! per decision and the summary, and with `--out` downloads the flight's MCAP log. An orchard
//! job flies an episode instead: `aviary fly --job ID --scenario head-on [--seed N]`.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use aviary_proto::flights::{FlightEvent, FlightRequest, FlightSpeed, InstructionFrom, StartPose};
use aviary_proto::world::{OrchardScenario, WorldKind};
use aviary_server::client;
use clap::Args;

use super::UsageError;
use super::remote::{Connection, check};

/// Arguments of `aviary fly`.
#[derive(Debug, Args)]
pub struct FlyArgs {
    /// A finished `pvn2-supervised` or `pvn2-sureal` job, or an orchard job (with
    /// `--scenario`).
    #[arg(long)]
    job: String,
    /// The instruction to fly (1-500 characters).
    #[arg(
        long,
        required_unless_present_any = ["generated", "scenario"],
        conflicts_with_all = ["generated", "scenario"]
    )]
    instruction: Option<String>,
    /// An orchard job's scenario: head-on, hidden or no-fruit (then no instruction).
    #[arg(long, value_parser = parse_scenario, conflicts_with_all = ["generated", "layout_seed", "world", "checkpoint", "start"])]
    scenario: Option<OrchardScenario>,
    /// An orchard episode's seed (default: the scenario's first evaluation episode).
    #[arg(long, requires = "scenario")]
    seed: Option<u64>,
    /// Fly the layout's generated instruction instead (scored: success and EMD).
    #[arg(long)]
    generated: bool,
    /// The generated layout (default 0).
    #[arg(long)]
    layout_seed: Option<u64>,
    /// The arena family: arena-cage (default) or arena-large.
    #[arg(long, value_parser = parse_world)]
    world: Option<WorldKind>,
    /// One of the job's Stage 1 checkpoints (`stage1-step-N`; default: its final networks).
    #[arg(long)]
    checkpoint: Option<String>,
    /// Start pose `X,Y,YAW` (metres, metres, radians; default: the layout's generated start).
    #[arg(long, value_parser = parse_start)]
    start: Option<StartPose>,
    /// Most decisions (default: the arena's horizon).
    #[arg(long)]
    max_actions: Option<u32>,
    /// Fly as fast as possible instead of in real time.
    #[arg(long)]
    fast: bool,
    /// Write the flight's MCAP log here when it ends.
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    conn: Connection,
}

fn parse_world(s: &str) -> Result<WorldKind, String> {
    match WorldKind::parse(s) {
        Some(w @ (WorldKind::ArenaCage | WorldKind::ArenaLarge)) => Ok(w),
        _ => Err(format!("{s:?}: must be arena-cage or arena-large")),
    }
}

fn parse_scenario(s: &str) -> Result<OrchardScenario, String> {
    OrchardScenario::parse(s).ok_or_else(|| format!("{s:?}: must be head-on, hidden or no-fruit"))
}

fn parse_start(s: &str) -> Result<StartPose, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{s:?}: {e}; expected X,Y,YAW"))?;
    match v.as_slice() {
        [x, y, yaw] => Ok(StartPose {
            x: *x,
            y: *y,
            yaw: *yaw,
        }),
        _ => Err(format!("{s:?}: expected three numbers X,Y,YAW")),
    }
}

/// One line of a decision.
fn decision_line(d: &aviary_proto::flights::FlightDecision) -> String {
    let p = &d.pose;
    format!(
        "#{:<3} t {:5.1} s  at ({:5.2}, {:5.2}) yaw {:+.2}  v {:.2} m/s  w {:+.2} rad/s  P(stop) {:.2}{}",
        d.index,
        d.t,
        p.position[0],
        p.position[1],
        p.yaw,
        d.action.v,
        d.action.w,
        d.action.p_stop,
        match (&d.action.mode, d.action.stop) {
            (Some(mode), _) => format!("  {mode}"),
            (None, true) => "  STOP".to_string(),
            (None, false) => String::new(),
        }
    )
}

/// The summary as lines.
fn summary_lines(s: &aviary_proto::flights::FlightSummary) -> Vec<String> {
    let mut out = vec![format!(
        "{} after {} decisions ({:.1} s sim, {:.2} m flown), ended at ({:.2}, {:.2})",
        s.ended,
        s.decisions,
        s.sim_time_s,
        s.path_length_m,
        s.final_pose.position[0],
        s.final_pose.position[1]
    )];
    for l in &s.landmarks {
        out.push(format!("  {}: {:.2} m away", l.name, l.distance_m));
    }
    if !s.unknown_words.is_empty() {
        out.push(format!(
            "  words the policy does not know: {}",
            s.unknown_words.join(", ")
        ));
    }
    if let Some(d) = s.fruit_distance_m {
        out.push(format!(
            "  {} ({d:.2} m from the pre-grasp pose{})",
            if s.success == Some(true) {
                "reached the fruit"
            } else {
                "did not reach the fruit"
            },
            if s.fruit_seen == Some(false) {
                "; the fruit never showed"
            } else {
                ""
            }
        ));
    }
    if let (Some(ok), Some(emd)) = (s.success, s.emd_m) {
        out.push(format!(
            "  {} (EMD {emd:.3} m, stop distance {:.2} m)",
            if ok { "success" } else { "no success" },
            s.stop_distance_m.unwrap_or(f64::NAN)
        ));
    }
    out
}

/// Runs `aviary fly`.
pub fn run(a: FlyArgs) -> anyhow::Result<()> {
    if a.job.is_empty()
        || !a
            .job
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
    {
        return Err(UsageError(format!("--job: {:?} is not a job id", a.job)).into());
    }
    let speed = Some(if a.fast {
        FlightSpeed::Max
    } else {
        FlightSpeed::RealTime
    });
    let req = if a.scenario.is_some() {
        FlightRequest {
            job: a.job.clone(),
            scenario: a.scenario,
            seed: a.seed,
            max_actions: a.max_actions,
            speed,
            ..FlightRequest::default()
        }
    } else {
        FlightRequest {
            job: a.job.clone(),
            checkpoint: a.checkpoint.clone(),
            world: Some(a.world.unwrap_or(WorldKind::ArenaCage)),
            layout_seed: Some(a.layout_seed.unwrap_or(0)),
            instruction: a.instruction.clone(),
            instruction_from: Some(if a.generated {
                InstructionFrom::Generated
            } else {
                InstructionFrom::Typed
            }),
            start: a.start,
            max_actions: a.max_actions,
            speed,
            ..FlightRequest::default()
        }
    };
    let body = serde_json::to_vec(&req)?;
    let r = check(a.conn.request("POST", "/v1/flights", Some(&body))?, "fly")?;
    let flight: aviary_proto::flights::Flight =
        serde_json::from_slice(&r.body).context("reading the flight")?;
    let mut out = std::io::stdout();
    match flight.scenario {
        Some(scenario) => writeln!(
            out,
            "{}: {} orchard episode {} from ({:.2}, {:.2})",
            flight.id,
            scenario.as_str(),
            flight.layout_seed,
            flight.start.x,
            flight.start.y
        )?,
        None => writeln!(
            out,
            "{}: {:?} in {} layout {} from ({:.2}, {:.2})",
            flight.id,
            flight.instruction,
            flight.world.as_str(),
            flight.layout_seed,
            flight.start.x,
            flight.start.y
        )?,
    }
    let addr = a.conn.addr()?;
    let token = a.conn.token()?;
    let path = format!("/v1/flights/{}/events", flight.id);
    let mut failure = None;
    let (status, _) = client::follow_sse(&addr, &path, &token, None, |ev| {
        match serde_json::from_value::<FlightEvent>(ev.data.clone()) {
            Ok(FlightEvent::Decision(d)) => {
                let _ = writeln!(out, "{}", decision_line(&d));
            }
            Ok(FlightEvent::Summary { summary, .. }) => {
                for l in summary_lines(&summary) {
                    let _ = writeln!(out, "{l}");
                }
            }
            Ok(FlightEvent::Error { message }) => failure = Some(message),
            Err(_) => {}
        }
        let _ = out.flush();
        false
    })
    .with_context(|| format!("GET http://{addr}{path}"))?;
    if status != 200 {
        check(a.conn.request("GET", &path, None)?, "fly")?;
    }
    if let Some(m) = failure {
        anyhow::bail!("the flight failed: {m}");
    }
    if let Some(p) = &a.out {
        let r = check(
            a.conn
                .request("GET", &format!("/v1/flights/{}/log", flight.id), None)?,
            "log",
        )?;
        std::fs::write(p, &r.body).with_context(|| format!("writing {}", p.display()))?;
        writeln!(out, "log: {} ({} bytes)", p.display(), r.body.len())?;
    }
    Ok(())
}
