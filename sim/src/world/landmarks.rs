//! The landmark catalogue: 63 objects built from primitives, each with referring phrases.
//!
//! The first 15 entries are the drone cage's objects (drif's physical arena); arenas draw
//! from a prefix of the catalogue (`ArenaConfig::landmark_pool`). Dimensions are metres at
//! cage scale (scaled by `ArenaConfig::landmark_scale`); offsets are from the centre of the
//! object's base on the ground to the centre of each part.

use aviary_proto::world::LandmarkSet;

pub use super::landmark_def::{LandmarkDef, PartDef};
use super::landmark_def::{ball, bx, cone, cyl};
use super::novel_objects::{is_held_out, novel_objects};

const RED: [f32; 3] = [0.80, 0.08, 0.06];
const DARK_RED: [f32; 3] = [0.45, 0.03, 0.04];
const ORANGE: [f32; 3] = [0.95, 0.40, 0.05];
const YELLOW: [f32; 3] = [0.95, 0.85, 0.10];
const GREEN: [f32; 3] = [0.15, 0.55, 0.12];
const DARK_GREEN: [f32; 3] = [0.05, 0.30, 0.08];
const LIME: [f32; 3] = [0.55, 0.85, 0.20];
const BLUE: [f32; 3] = [0.10, 0.25, 0.85];
const SKY_BLUE: [f32; 3] = [0.35, 0.65, 0.95];
const PURPLE: [f32; 3] = [0.50, 0.15, 0.65];
const PINK: [f32; 3] = [0.95, 0.45, 0.70];
const BROWN: [f32; 3] = [0.42, 0.25, 0.10];
const DARK_BROWN: [f32; 3] = [0.22, 0.13, 0.06];
const TAN: [f32; 3] = [0.80, 0.65, 0.42];
const WHITE: [f32; 3] = [0.92, 0.92, 0.90];
const GREY: [f32; 3] = [0.50, 0.50, 0.50];
const DARK_GREY: [f32; 3] = [0.22, 0.22, 0.24];
const BLACK: [f32; 3] = [0.05, 0.05, 0.05];
const TERRACOTTA: [f32; 3] = [0.72, 0.33, 0.18];
const SILVER: [f32; 3] = [0.75, 0.77, 0.80];
const GOLD: [f32; 3] = [0.85, 0.65, 0.15];
const CREAM: [f32; 3] = [0.95, 0.90, 0.75];
const TEAL: [f32; 3] = [0.05, 0.55, 0.55];

/// The catalogue, cage objects first.
pub static CATALOGUE: [LandmarkDef; 63] = [
    // ---- the drone cage's 15 objects ----
    LandmarkDef {
        name: "planter",
        phrases: &[
            "the planter",
            "the plant pot",
            "the potted plant",
            "the flower pot",
        ],
        parts: &[
            cyl(0.16, 0.14, [0.0, 0.0, 0.14], TERRACOTTA),
            ball(0.2, [0.0, 0.0, 0.42], GREEN),
        ],
    },
    LandmarkDef {
        name: "globe",
        phrases: &[
            "the globe",
            "the blue ball",
            "the planet earth",
            "the world globe",
        ],
        parts: &[
            cyl(0.03, 0.2, [0.0, 0.0, 0.2], DARK_GREY),
            ball(0.22, [0.0, 0.0, 0.58], BLUE),
        ],
    },
    LandmarkDef {
        name: "gorilla",
        phrases: &[
            "the gorilla",
            "the ape",
            "the big monkey",
            "the black gorilla",
        ],
        parts: &[
            bx(0.18, 0.22, 0.3, [0.0, 0.0, 0.3], BLACK),
            ball(0.13, [0.0, 0.0, 0.72], DARK_GREY),
        ],
    },
    LandmarkDef {
        name: "mushroom",
        phrases: &["the mushroom", "the red mushroom", "the toadstool"],
        parts: &[
            cyl(0.07, 0.2, [0.0, 0.0, 0.2], CREAM),
            cyl(0.26, 0.06, [0.0, 0.0, 0.46], RED),
        ],
    },
    LandmarkDef {
        name: "palm-tree",
        phrases: &[
            "the palm tree",
            "the palm",
            "the tropical tree",
            "the coconut tree",
        ],
        parts: &[
            cyl(0.06, 0.55, [0.0, 0.0, 0.55], BROWN),
            cone(0.34, 0.12, [0.0, 0.0, 1.22], LIME),
        ],
    },
    LandmarkDef {
        name: "rock",
        phrases: &["the rock", "the boulder", "the grey stone", "the stone"],
        parts: &[ball(0.28, [0.0, 0.0, 0.16], GREY)],
    },
    LandmarkDef {
        name: "banana",
        phrases: &["the banana", "the yellow banana", "the big banana"],
        parts: &[
            bx(0.3, 0.08, 0.08, [0.0, 0.0, 0.08], YELLOW),
            bx(0.05, 0.05, 0.05, [0.3, 0.0, 0.18], DARK_BROWN),
        ],
    },
    LandmarkDef {
        name: "traffic-cone",
        phrases: &[
            "the traffic cone",
            "the cone",
            "the orange cone",
            "the pylon",
        ],
        parts: &[
            bx(0.2, 0.2, 0.02, [0.0, 0.0, 0.02], BLACK),
            cone(0.16, 0.3, [0.0, 0.0, 0.34], ORANGE),
        ],
    },
    LandmarkDef {
        name: "phone-booth",
        phrases: &[
            "the phone booth",
            "the telephone box",
            "the red booth",
            "the phone box",
        ],
        parts: &[
            bx(0.2, 0.2, 0.6, [0.0, 0.0, 0.6], RED),
            bx(0.21, 0.21, 0.04, [0.0, 0.0, 1.22], DARK_RED),
        ],
    },
    LandmarkDef {
        name: "apple",
        phrases: &["the apple", "the red apple", "the big apple"],
        parts: &[
            ball(0.22, [0.0, 0.0, 0.22], RED),
            cyl(0.02, 0.06, [0.0, 0.0, 0.48], DARK_BROWN),
        ],
    },
    LandmarkDef {
        name: "stop-sign",
        phrases: &[
            "the stop sign",
            "the sign",
            "the red sign",
            "the octagonal sign",
        ],
        parts: &[
            cyl(0.025, 0.4, [0.0, 0.0, 0.4], SILVER),
            bx(0.2, 0.02, 0.2, [0.0, 0.0, 0.98], RED),
        ],
    },
    LandmarkDef {
        name: "blue-box",
        phrases: &["the blue box", "the blue cube", "the box", "the blue crate"],
        parts: &[bx(0.2, 0.2, 0.2, [0.0, 0.0, 0.2], SKY_BLUE)],
    },
    LandmarkDef {
        name: "watermelon",
        phrases: &[
            "the watermelon",
            "the melon",
            "the melon wedge",
            "the fruit slice",
        ],
        parts: &[
            bx(0.25, 0.12, 0.12, [0.0, 0.0, 0.12], DARK_GREEN),
            bx(0.22, 0.1, 0.03, [0.0, 0.0, 0.26], RED),
        ],
    },
    LandmarkDef {
        name: "red-brick",
        phrases: &[
            "the red lego",
            "the red brick",
            "the red cube",
            "the lego block",
        ],
        parts: &[
            bx(0.24, 0.12, 0.1, [0.0, 0.0, 0.1], RED),
            cyl(0.05, 0.03, [0.12, 0.0, 0.23], RED),
            cyl(0.05, 0.03, [-0.12, 0.0, 0.23], RED),
        ],
    },
    LandmarkDef {
        name: "pink-flowers",
        phrases: &[
            "the pink flowers",
            "the flowers",
            "the flower bed",
            "the pink bush",
        ],
        parts: &[
            cyl(0.24, 0.08, [0.0, 0.0, 0.08], DARK_GREEN),
            ball(0.18, [0.0, 0.0, 0.28], PINK),
        ],
    },
    // ---- the rest of the large world's 63 ----
    LandmarkDef {
        name: "barrel",
        phrases: &["the barrel", "the oil drum", "the drum", "the blue barrel"],
        parts: &[
            cyl(0.2, 0.3, [0.0, 0.0, 0.3], BLUE),
            cyl(0.21, 0.02, [0.0, 0.0, 0.3], DARK_GREY),
        ],
    },
    LandmarkDef {
        name: "bench",
        phrases: &["the bench", "the park bench", "the wooden bench"],
        parts: &[
            bx(0.4, 0.14, 0.03, [0.0, 0.0, 0.3], BROWN),
            bx(0.03, 0.12, 0.14, [0.33, 0.0, 0.14], DARK_GREY),
            bx(0.03, 0.12, 0.14, [-0.33, 0.0, 0.14], DARK_GREY),
        ],
    },
    LandmarkDef {
        name: "bush",
        phrases: &["the bush", "the shrub", "the green bush", "the hedge"],
        parts: &[
            ball(0.3, [0.0, 0.0, 0.26], DARK_GREEN),
            ball(0.2, [0.18, 0.0, 0.2], GREEN),
        ],
    },
    LandmarkDef {
        name: "cactus",
        phrases: &["the cactus", "the green cactus", "the desert plant"],
        parts: &[
            cyl(0.09, 0.45, [0.0, 0.0, 0.45], GREEN),
            cyl(0.05, 0.15, [0.16, 0.0, 0.55], GREEN),
        ],
    },
    LandmarkDef {
        name: "car",
        phrases: &["the car", "the red car", "the vehicle", "the automobile"],
        parts: &[
            bx(0.4, 0.2, 0.1, [0.0, 0.0, 0.16], RED),
            bx(0.2, 0.18, 0.08, [-0.05, 0.0, 0.34], SKY_BLUE),
            cyl(0.06, 0.2, [0.0, 0.0, 0.06], BLACK),
        ],
    },
    LandmarkDef {
        name: "boat",
        phrases: &[
            "the boat",
            "the rowing boat",
            "the white boat",
            "the dinghy",
        ],
        parts: &[
            bx(0.42, 0.16, 0.09, [0.0, 0.0, 0.09], WHITE),
            bx(0.3, 0.12, 0.03, [0.0, 0.0, 0.2], BLUE),
        ],
    },
    LandmarkDef {
        name: "dumpster",
        phrases: &[
            "the dumpster",
            "the skip",
            "the green bin",
            "the garbage container",
        ],
        parts: &[
            bx(0.38, 0.24, 0.26, [0.0, 0.0, 0.26], DARK_GREEN),
            bx(0.4, 0.26, 0.02, [0.0, 0.0, 0.54], BLACK),
        ],
    },
    LandmarkDef {
        name: "fire-hydrant",
        phrases: &["the fire hydrant", "the hydrant", "the red hydrant"],
        parts: &[
            cyl(0.09, 0.25, [0.0, 0.0, 0.25], RED),
            ball(0.1, [0.0, 0.0, 0.52], RED),
            cyl(0.04, 0.15, [0.0, 0.0, 0.32], GOLD),
        ],
    },
    LandmarkDef {
        name: "mailbox",
        phrases: &[
            "the mailbox",
            "the post box",
            "the letter box",
            "the blue mailbox",
        ],
        parts: &[
            cyl(0.03, 0.3, [0.0, 0.0, 0.3], DARK_GREY),
            bx(0.16, 0.1, 0.1, [0.0, 0.0, 0.68], BLUE),
        ],
    },
    LandmarkDef {
        name: "pine-tree",
        phrases: &[
            "the pine tree",
            "the fir tree",
            "the christmas tree",
            "the conifer",
        ],
        parts: &[
            cyl(0.06, 0.15, [0.0, 0.0, 0.15], DARK_BROWN),
            cone(0.32, 0.5, [0.0, 0.0, 0.8], DARK_GREEN),
        ],
    },
    LandmarkDef {
        name: "oak-tree",
        phrases: &["the oak tree", "the big tree", "the leafy tree", "the oak"],
        parts: &[
            cyl(0.08, 0.35, [0.0, 0.0, 0.35], BROWN),
            ball(0.36, [0.0, 0.0, 0.95], GREEN),
        ],
    },
    LandmarkDef {
        name: "pillar",
        phrases: &["the pillar", "the column", "the white pillar", "the post"],
        parts: &[
            cyl(0.12, 0.7, [0.0, 0.0, 0.7], WHITE),
            bx(0.16, 0.16, 0.04, [0.0, 0.0, 1.42], WHITE),
        ],
    },
    LandmarkDef {
        name: "pyramid",
        phrases: &["the pyramid", "the golden pyramid", "the triangle"],
        parts: &[cone(0.34, 0.3, [0.0, 0.0, 0.3], GOLD)],
    },
    LandmarkDef {
        name: "snowman",
        phrases: &["the snowman", "the snow man", "the white snowman"],
        parts: &[
            ball(0.22, [0.0, 0.0, 0.22], WHITE),
            ball(0.15, [0.0, 0.0, 0.56], WHITE),
            cone(0.03, 0.06, [0.16, 0.0, 0.58], ORANGE),
        ],
    },
    LandmarkDef {
        name: "teddy-bear",
        phrases: &[
            "the teddy bear",
            "the bear",
            "the brown teddy",
            "the stuffed bear",
        ],
        parts: &[
            ball(0.2, [0.0, 0.0, 0.2], TAN),
            ball(0.13, [0.0, 0.0, 0.5], TAN),
            ball(0.04, [0.0, 0.1, 0.62], BROWN),
        ],
    },
    LandmarkDef {
        name: "chair",
        phrases: &["the chair", "the yellow chair", "the seat"],
        parts: &[
            bx(0.18, 0.18, 0.03, [0.0, 0.0, 0.3], YELLOW),
            bx(0.02, 0.18, 0.2, [-0.16, 0.0, 0.52], YELLOW),
            bx(0.16, 0.16, 0.14, [0.0, 0.0, 0.14], DARK_GREY),
        ],
    },
    LandmarkDef {
        name: "table",
        phrases: &["the table", "the wooden table", "the picnic table"],
        parts: &[
            bx(0.34, 0.24, 0.03, [0.0, 0.0, 0.44], TAN),
            cyl(0.05, 0.21, [0.0, 0.0, 0.21], DARK_BROWN),
        ],
    },
    LandmarkDef {
        name: "tent",
        phrases: &["the tent", "the orange tent", "the camping tent"],
        parts: &[cone(0.38, 0.35, [0.0, 0.0, 0.35], ORANGE)],
    },
    LandmarkDef {
        name: "tyre",
        phrases: &["the tyre", "the tire", "the black tyre", "the wheel"],
        parts: &[
            cyl(0.26, 0.08, [0.0, 0.0, 0.08], BLACK),
            cyl(0.12, 0.09, [0.0, 0.0, 0.09], DARK_GREY),
        ],
    },
    LandmarkDef {
        name: "anvil",
        phrases: &["the anvil", "the iron anvil", "the black anvil"],
        parts: &[
            bx(0.12, 0.1, 0.12, [0.0, 0.0, 0.12], DARK_GREY),
            bx(0.26, 0.11, 0.06, [0.04, 0.0, 0.3], DARK_GREY),
        ],
    },
    LandmarkDef {
        name: "bucket",
        phrases: &["the bucket", "the pail", "the purple bucket"],
        parts: &[cyl(0.16, 0.16, [0.0, 0.0, 0.16], PURPLE)],
    },
    LandmarkDef {
        name: "ladder",
        phrases: &["the ladder", "the step ladder", "the wooden ladder"],
        parts: &[
            bx(0.02, 0.02, 0.6, [0.0, 0.18, 0.6], TAN),
            bx(0.02, 0.02, 0.6, [0.0, -0.18, 0.6], TAN),
            bx(0.02, 0.18, 0.02, [0.0, 0.0, 0.6], TAN),
        ],
    },
    LandmarkDef {
        name: "pumpkin",
        phrases: &["the pumpkin", "the orange pumpkin", "the jack o'lantern"],
        parts: &[
            ball(0.24, [0.0, 0.0, 0.2], ORANGE),
            cyl(0.03, 0.05, [0.0, 0.0, 0.46], DARK_GREEN),
        ],
    },
    LandmarkDef {
        name: "bell",
        phrases: &["the bell", "the golden bell", "the big bell"],
        parts: &[
            cone(0.24, 0.22, [0.0, 0.0, 0.22], GOLD),
            ball(0.06, [0.0, 0.0, 0.46], GOLD),
        ],
    },
    LandmarkDef {
        name: "fountain",
        phrases: &["the fountain", "the water fountain", "the pool"],
        parts: &[
            cyl(0.38, 0.1, [0.0, 0.0, 0.1], GREY),
            cyl(0.06, 0.25, [0.0, 0.0, 0.35], SKY_BLUE),
        ],
    },
    LandmarkDef {
        name: "hay-bale",
        phrases: &["the hay bale", "the hay", "the straw bale"],
        parts: &[bx(0.3, 0.18, 0.18, [0.0, 0.0, 0.18], YELLOW)],
    },
    LandmarkDef {
        name: "log-pile",
        phrases: &["the log pile", "the logs", "the firewood", "the wood pile"],
        parts: &[
            bx(0.3, 0.2, 0.08, [0.0, 0.0, 0.08], BROWN),
            bx(0.3, 0.14, 0.07, [0.0, 0.0, 0.23], DARK_BROWN),
        ],
    },
    LandmarkDef {
        name: "rubber-duck",
        phrases: &[
            "the rubber duck",
            "the duck",
            "the yellow duck",
            "the duckie",
        ],
        parts: &[
            ball(0.2, [0.0, 0.0, 0.18], YELLOW),
            ball(0.12, [0.12, 0.0, 0.42], YELLOW),
            cone(0.05, 0.04, [0.26, 0.0, 0.42], ORANGE),
        ],
    },
    LandmarkDef {
        name: "lighthouse",
        phrases: &["the lighthouse", "the light house", "the striped tower"],
        parts: &[
            cyl(0.16, 0.3, [0.0, 0.0, 0.3], RED),
            cyl(0.14, 0.3, [0.0, 0.0, 0.9], WHITE),
            cone(0.16, 0.1, [0.0, 0.0, 1.3], DARK_RED),
        ],
    },
    LandmarkDef {
        name: "traffic-light",
        phrases: &["the traffic light", "the traffic signal", "the stop light"],
        parts: &[
            cyl(0.03, 0.45, [0.0, 0.0, 0.45], DARK_GREY),
            bx(0.08, 0.08, 0.2, [0.0, 0.0, 1.08], BLACK),
            ball(0.05, [0.08, 0.0, 1.2], GREEN),
        ],
    },
    LandmarkDef {
        name: "stool",
        phrases: &["the stool", "the bar stool", "the red stool"],
        parts: &[
            cyl(0.16, 0.03, [0.0, 0.0, 0.5], DARK_RED),
            cyl(0.03, 0.24, [0.0, 0.0, 0.24], SILVER),
        ],
    },
    LandmarkDef {
        name: "mug",
        phrases: &["the mug", "the cup", "the coffee mug", "the white cup"],
        parts: &[
            cyl(0.15, 0.18, [0.0, 0.0, 0.18], WHITE),
            bx(0.05, 0.03, 0.08, [0.18, 0.0, 0.2], WHITE),
        ],
    },
    LandmarkDef {
        name: "orange",
        phrases: &["the orange", "the big orange", "the citrus"],
        parts: &[ball(0.22, [0.0, 0.0, 0.22], ORANGE)],
    },
    LandmarkDef {
        name: "lamp-post",
        phrases: &[
            "the lamp post",
            "the street lamp",
            "the lamp",
            "the light pole",
        ],
        parts: &[
            cyl(0.03, 0.65, [0.0, 0.0, 0.65], BLACK),
            ball(0.09, [0.0, 0.0, 1.36], CREAM),
        ],
    },
    LandmarkDef {
        name: "well",
        phrases: &["the well", "the wishing well", "the stone well"],
        parts: &[
            cyl(0.3, 0.16, [0.0, 0.0, 0.16], GREY),
            cone(0.34, 0.1, [0.0, 0.0, 0.7], DARK_RED),
            cyl(0.02, 0.2, [0.26, 0.0, 0.5], BROWN),
        ],
    },
    LandmarkDef {
        name: "windmill",
        phrases: &["the windmill", "the wind mill", "the mill"],
        parts: &[
            cyl(0.18, 0.45, [0.0, 0.0, 0.45], CREAM),
            cone(0.2, 0.12, [0.0, 0.0, 1.02], DARK_RED),
            bx(0.02, 0.3, 0.04, [0.19, 0.0, 0.85], BROWN),
        ],
    },
    LandmarkDef {
        name: "house",
        phrases: &[
            "the house",
            "the little house",
            "the cottage",
            "the white house",
        ],
        parts: &[
            bx(0.34, 0.3, 0.24, [0.0, 0.0, 0.24], WHITE),
            cone(0.44, 0.18, [0.0, 0.0, 0.66], DARK_RED),
        ],
    },
    LandmarkDef {
        name: "tower",
        phrases: &["the tower", "the stone tower", "the castle tower"],
        parts: &[
            cyl(0.2, 0.7, [0.0, 0.0, 0.7], GREY),
            cyl(0.24, 0.06, [0.0, 0.0, 1.46], DARK_GREY),
        ],
    },
    LandmarkDef {
        name: "statue",
        phrases: &[
            "the statue",
            "the sculpture",
            "the bronze statue",
            "the monument",
        ],
        parts: &[
            bx(0.2, 0.2, 0.15, [0.0, 0.0, 0.15], GREY),
            cyl(0.08, 0.3, [0.0, 0.0, 0.6], GOLD),
            ball(0.08, [0.0, 0.0, 0.98], GOLD),
        ],
    },
    LandmarkDef {
        name: "crate",
        phrases: &[
            "the crate",
            "the wooden crate",
            "the wooden box",
            "the cargo box",
        ],
        parts: &[bx(0.22, 0.22, 0.22, [0.0, 0.0, 0.22], TAN)],
    },
    LandmarkDef {
        name: "trash-can",
        phrases: &[
            "the trash can",
            "the bin",
            "the garbage can",
            "the silver bin",
        ],
        parts: &[
            cyl(0.14, 0.26, [0.0, 0.0, 0.26], SILVER),
            cyl(0.15, 0.02, [0.0, 0.0, 0.54], DARK_GREY),
        ],
    },
    LandmarkDef {
        name: "umbrella",
        phrases: &["the umbrella", "the parasol", "the beach umbrella"],
        parts: &[
            cyl(0.02, 0.45, [0.0, 0.0, 0.45], WHITE),
            cone(0.38, 0.1, [0.0, 0.0, 0.98], TEAL),
        ],
    },
    LandmarkDef {
        name: "piano",
        phrases: &["the piano", "the black piano", "the grand piano"],
        parts: &[
            bx(0.34, 0.2, 0.22, [0.0, 0.0, 0.22], BLACK),
            bx(0.3, 0.05, 0.02, [0.0, -0.22, 0.38], WHITE),
        ],
    },
    LandmarkDef {
        name: "road-barrier",
        phrases: &[
            "the road barrier",
            "the barrier",
            "the roadblock",
            "the striped barrier",
        ],
        parts: &[
            bx(0.4, 0.04, 0.06, [0.0, 0.0, 0.4], ORANGE),
            bx(0.03, 0.03, 0.2, [0.34, 0.0, 0.2], WHITE),
            bx(0.03, 0.03, 0.2, [-0.34, 0.0, 0.2], WHITE),
        ],
    },
    LandmarkDef {
        name: "tombstone",
        phrases: &["the tombstone", "the gravestone", "the headstone"],
        parts: &[
            bx(0.18, 0.06, 0.26, [0.0, 0.0, 0.26], DARK_GREY),
            bx(0.24, 0.12, 0.03, [0.0, 0.0, 0.03], GREY),
        ],
    },
    LandmarkDef {
        name: "igloo",
        phrases: &["the igloo", "the ice house", "the snow hut"],
        parts: &[
            ball(0.34, [0.0, 0.0, 0.0], WHITE),
            bx(0.1, 0.12, 0.1, [0.34, 0.0, 0.1], SKY_BLUE),
        ],
    },
    LandmarkDef {
        name: "gift-box",
        phrases: &[
            "the gift box",
            "the present",
            "the gift",
            "the purple present",
        ],
        parts: &[
            bx(0.18, 0.18, 0.16, [0.0, 0.0, 0.16], PURPLE),
            bx(0.19, 0.03, 0.17, [0.0, 0.0, 0.16], GOLD),
        ],
    },
    LandmarkDef {
        name: "beach-ball",
        phrases: &["the beach ball", "the ball", "the striped ball"],
        parts: &[
            ball(0.2, [0.0, 0.0, 0.2], PINK),
            cyl(0.205, 0.04, [0.0, 0.0, 0.2], WHITE),
        ],
    },
];

/// The landmark called `name`: a catalogue entry or a novel object.
pub fn find(name: &str) -> Option<&'static LandmarkDef> {
    CATALOGUE
        .iter()
        .chain(novel_objects().iter())
        .find(|d| d.name == name)
}

/// Every landmark identity a learner may be asked to tell apart: the catalogue's entries,
/// then the novel objects (the size of a landmark-class output).
pub fn class_count() -> usize {
    CATALOGUE.len() + novel_objects().len()
}

/// The class of the landmark called `name`, `0..class_count()`: its catalogue index, or the
/// catalogue's length plus its index among the novel objects.
pub fn class_index(name: &str) -> Option<usize> {
    CATALOGUE
        .iter()
        .chain(novel_objects().iter())
        .position(|d| d.name == name)
}

/// The landmarks an arena of `set` draws from; `landmark_pool` is the catalogue prefix
/// (unused by [`LandmarkSet::Unseen`]).
pub fn pool(set: LandmarkSet, landmark_pool: usize) -> Vec<&'static LandmarkDef> {
    let catalogue = CATALOGUE[..landmark_pool.min(CATALOGUE.len())].iter();
    match set {
        LandmarkSet::Catalogue => catalogue.collect(),
        LandmarkSet::Seen => catalogue
            .chain(novel_objects().iter().filter(|d| !is_held_out(d.name)))
            .collect(),
        LandmarkSet::Unseen => novel_objects()
            .iter()
            .filter(|d| is_held_out(d.name))
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_landmark_has_one_class() {
        let n = class_count();
        let mut seen = std::collections::HashSet::new();
        for d in CATALOGUE.iter().chain(novel_objects().iter()) {
            let c = class_index(d.name).unwrap_or(usize::MAX);
            assert!(c < n, "{}", d.name);
            assert!(seen.insert(c), "{} shares class {c}", d.name);
        }
        assert_eq!(class_index(CATALOGUE[3].name), Some(3));
        assert_eq!(class_index("no such object"), None);
    }

    #[test]
    fn pools_split_the_novel_objects_by_name() {
        let seen = pool(LandmarkSet::Seen, 15);
        let unseen = pool(LandmarkSet::Unseen, 15);
        assert_eq!(pool(LandmarkSet::Catalogue, 15).len(), 15);
        assert_eq!(seen.len(), 15 + novel_objects().len() - unseen.len());
        assert!(unseen.len() >= 8);
        for u in &unseen {
            assert!(seen.iter().all(|s| s.name != u.name));
            assert_eq!(find(u.name).map(|d| d.name), Some(u.name));
        }
        assert_eq!(find("planter").map(|d| d.name), Some("planter"));
        assert!(find("unicorn").is_none());
    }

    #[test]
    fn catalogue_is_well_formed() {
        let mut names = std::collections::BTreeSet::new();
        for def in CATALOGUE.iter() {
            assert!(names.insert(def.name), "duplicate name {}", def.name);
            assert!(
                (3..=5).contains(&def.phrases.len()),
                "{} has {} phrases",
                def.name,
                def.phrases.len()
            );
            for p in def.phrases {
                assert!(p.starts_with("the "), "{p}");
            }
            assert!(!def.parts.is_empty());
            let r = def.footprint_radius();
            assert!((0.05..=0.55).contains(&r), "{} footprint {r}", def.name);
            assert!(
                (0.1..=1.6).contains(&def.height()),
                "{} height {}",
                def.name,
                def.height()
            );
        }
        assert_eq!(names.len(), 63);
    }
}
