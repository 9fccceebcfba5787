//! PVN2-BC's Stage 2 on oracle data: the control network, behaviour-cloned on the oracle's
//! actions given the oracle's visitation distributions (the labels of each recorded step),
//! predicts held-out flights' actions far better than before training: it stops where the
//! oracle stopped (and flies on where it flew on) and turns the way it turned. Measured here:
//! held-out loss 2.30 -> 0.55, turn direction right on 100 of 110 turning steps.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_learners::lingunet::LingUNetConfig;
use aviary_learners::pvn::control::{
    ControlInput, ControlNet, bc_loss, bc_targets, greedy_commands,
};
use aviary_learners::pvn::oracle_data::{OracleEpisode, oracle_specs, record_oracle};
use aviary_learners::pvn::stage1::{EpisodeGeometry, Stage1Config};
use aviary_proto::WorldKind;
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::render::Renderer;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor};

fn examples(
    cfg: &Stage1Config,
    eps: &[OracleEpisode],
    vision: &VisionConfig,
    device: &Device,
) -> (ControlInput, Tensor<2>, Vec<[f32; 3]>) {
    let (mut pt, mut pg, mut cov, mut inside, mut actions) =
        (vec![], vec![], vec![], vec![], vec![]);
    for ep in eps {
        let geo = EpisodeGeometry::new(cfg, ep, vision);
        let (t, g) = geo.labels(ep, device);
        let (c, i) = geo.ego_structure(device);
        pt.push(t);
        pg.push(g);
        cov.push(c);
        inside.push(i);
        actions.extend(ep.steps.iter().map(|s| s.action));
    }
    let x = ControlInput::from_distributions(
        Tensor::cat(pt, 0),
        Tensor::cat(pg, 0),
        Tensor::cat(cov, 0),
        Tensor::cat(inside, 0),
        cfg.ego_cells,
    );
    let y = bc_targets(&actions, device);
    (x, y, actions)
}

#[test]
fn behaviour_cloning_on_oracle_visitation_predicts_the_oracles_actions() {
    let mut renderer =
        Renderer::new().expect("a graphics adapter (./test installs mesa-vulkan-drivers)");
    let vision = VisionConfig::default();
    let train = record_oracle(
        &mut renderer,
        &oracle_specs(WorldKind::ArenaCage, 200, 48),
        &vision,
    )
    .unwrap();
    let test = record_oracle(
        &mut renderer,
        &oracle_specs(WorldKind::ArenaCage, 7000, 12),
        &vision,
    )
    .unwrap();
    let cfg = Stage1Config {
        lingunet: LingUNetConfig {
            size: 64,
            ..LingUNetConfig::default()
        },
        ..Stage1Config::default()
    };
    let device = Device::flex().autodiff();
    let (x, y, _) = examples(&cfg, &train, &vision, &device);
    let (tx, ty, tactions) = examples(&cfg, &test, &vision, &device);
    let mut net = aviary_learners::seeded_init::seeded(&device, 5, ControlNet::new);
    let mut optim: ModuleOptimizer = AdamConfig::new().init();
    let before: f32 = bc_loss(&net.forward(&tx), ty.clone()).into_scalar();
    for _ in 0..300 {
        let loss = bc_loss(&net.forward(&x), y.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(1e-3, net, grads);
    }
    let after: f32 = bc_loss(&net.forward(&tx), ty).into_scalar();
    let cmds = greedy_commands(&net.forward(&tx), 0.5);
    // Balanced: most steps fly on, so "never stop" would agree with most of them.
    let recall = |stop: bool| {
        let of: Vec<_> = tactions
            .iter()
            .zip(&cmds)
            .filter(|(a, _)| (a[2] == 1.0) == stop)
            .collect();
        of.iter().filter(|(_, c)| c.stop == stop).count() as f64 / of.len().max(1) as f64
    };
    let (stop_recall, fly_recall) = (recall(true), recall(false));
    let turning: Vec<_> = tactions
        .iter()
        .zip(&cmds)
        .filter(|(a, _)| a[1].abs() > 0.3)
        .collect();
    let sign = turning
        .iter()
        .filter(|(a, c)| (a[1] > 0.0) == (c.yaw_rate > 0.0))
        .count();
    println!(
        "stage 2 (BC on oracle maps): held-out loss {before:.3} -> {after:.3}; stop recall {stop_recall:.2}, fly-on recall {fly_recall:.2}; turn direction {sign}/{}",
        turning.len()
    );
    assert!(
        after < 0.5 * before,
        "held-out BC loss {before:.3} -> {after:.3}"
    );
    assert!(
        stop_recall >= 0.6 && fly_recall >= 0.9,
        "stop recall {stop_recall:.2}, fly-on recall {fly_recall:.2}"
    );
    assert!(
        sign as f64 >= 0.8 * turning.len() as f64,
        "turn direction {sign}/{}",
        turning.len()
    );
}
