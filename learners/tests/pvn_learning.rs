//! The instruction reaches the map: a text encoder and a LingUNet trained together put the
//! goal distribution where each of two instructions says, on the same map, which a network
//! ignoring the instruction cannot do (it can at best split the mass between both cells).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_learners::ground_map::grid::MapGrid;
use aviary_learners::lingunet::{LingUNet, LingUNetConfig};
use aviary_learners::pvn::labels::{VisitationLabel, goal_label};
use aviary_learners::pvn::visitation::{label_batch, soft_cross_entropy};
use aviary_learners::text::{TextEncoder, TextEncoderConfig, Vocabulary};
use aviary_sim::math::DVec2;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Distribution, Tensor};

#[derive(Module, Debug)]
struct Stage1 {
    text: TextEncoder,
    net: LingUNet,
}

#[test]
fn lingunet_learns_goals_that_depend_on_the_instruction() {
    let device = Device::flex().autodiff();
    let grid = MapGrid::global(DVec2::ZERO, 4.7, 16);
    let instructions = [
        "fly to the left corner and stop",
        "fly to the right corner and stop",
    ];
    let vocab = Vocabulary::build(instructions, 1);
    let cells = [(3usize, 3usize), (12usize, 12usize)];
    let labels: Vec<VisitationLabel> = cells
        .iter()
        .map(|&(r, c)| {
            let p = grid.cell_centre(r, c);
            goal_label(&grid, &[[p.x, p.y]], &vec![1.0; grid.len()])
        })
        .collect();
    let cfg = LingUNetConfig {
        input_channels: 3,
        size: 16,
        levels: 3,
        channels: 16,
        text: 16,
        text_kernels: 8,
        ..Default::default()
    };
    let text = TextEncoderConfig {
        vocabulary: vocab.len(),
        embedding: 16,
        hidden: 16,
    };
    let mut model = aviary_learners::seeded_init::seeded(&device, 1, |d| Stage1 {
        text: text.init(d),
        net: cfg.init(d),
    });
    let mut optim: ModuleOptimizer = AdamConfig::new().init();
    // One map for both instructions: only the text can tell the goals apart.
    let map: Tensor<4> =
        aviary_learners::seeded_init::random(&device, 2, [1, 3, 16, 16], Distribution::Default);
    let maps = Tensor::cat(vec![map.clone(), map], 0);
    let ids: Vec<Vec<usize>> = instructions.iter().map(|t| vocab.encode(t)).collect();
    let target = label_batch(&labels.iter().collect::<Vec<_>>(), &device);
    let uniform = ((16 * 16 + 1) as f64).ln();
    let mut last = f64::INFINITY;
    for _ in 0..150 {
        let text = model.text.forward(&ids, &device);
        let out = model.net.forward(maps.clone(), text);
        let loss = soft_cross_entropy(out.goal, target.clone());
        last = f64::from(loss.clone().into_scalar::<f32>());
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(2e-3, model, grads);
    }
    // Splitting the mass evenly between the two goal cells costs at least ln 2 over the best.
    assert!(
        last < 0.5,
        "goal loss {last:.3} (uniform {uniform:.3}, instruction-blind >= ln 2)"
    );
    let text = model.text.forward(&ids, &device);
    let goal = model.net.forward(maps, text).goal;
    for (i, &(r, c)) in cells.iter().enumerate() {
        let row = goal.clone().narrow(0, i, 1).reshape([16 * 16 + 1]);
        let best = row.argmax(0).into_scalar::<i64>() as usize;
        assert_eq!(best, r * 16 + c, "instruction {i}: goal at cell {best}");
    }
}
