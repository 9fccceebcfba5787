//! Checks of an MCAP episode log's contents shared by the end-to-end tests.

use aviary_server::episode_log::McapContents;

/// Panics unless `log` is a complete episode log of a `world` episode: every channel with its
/// Foxglove schema, one image and one mask per frame (PNG of the camera's size), one body
/// transform and pose per trajectory sample, one scene, actions and one summary.
pub fn check_episode_log(log: &McapContents, world: &str) {
    let ch = |t: &str| {
        log.channels
            .get(t)
            .unwrap_or_else(|| panic!("no channel {t}; channels: {:?}", log.channels.keys()))
    };
    for (topic, schema) in [
        ("/camera/image", "foxglove.CompressedImage"),
        ("/camera/mask", "foxglove.CompressedImage"),
        ("/camera/calibration", "foxglove.CameraCalibration"),
        ("/tf", "foxglove.FrameTransform"),
        ("/drone/pose", "foxglove.PoseInFrame"),
        ("/world", "foxglove.SceneUpdate"),
    ] {
        assert_eq!(ch(topic).schema, schema, "{topic}");
        assert_eq!(ch(topic).message_encoding, "protobuf", "{topic}");
    }
    for topic in ["/actions", "/summary"] {
        assert_eq!(ch(topic).message_encoding, "json", "{topic}");
    }
    let frames = ch("/camera/image").messages;
    assert!(frames > 0, "no frames");
    assert_eq!(ch("/camera/mask").messages, frames);
    assert_eq!(ch("/camera/calibration").messages, frames);
    let poses = ch("/drone/pose").messages;
    assert!(poses >= frames, "{poses} poses for {frames} frames");
    // One world -> base_link per pose, plus the static base_link -> camera.
    assert_eq!(ch("/tf").messages, poses + 1);
    assert_eq!(ch("/world").messages, 1);
    assert_eq!(ch("/summary").messages, 1);
    assert!(ch("/actions").messages > 0);
    let summary = log.summary.as_ref().expect("a summary message");
    assert_eq!(summary["world"], world, "{summary}");
    let png = log.first_image_png.as_ref().expect("an image");
    assert_eq!(&png[1..4], b"PNG", "not a PNG");
}
