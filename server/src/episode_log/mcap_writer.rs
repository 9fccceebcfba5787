//! Writes an episode as MCAP: `foxglove` Protobuf schemas for images, transforms, poses and
//! the scene; schemaless JSON for actions, the instruction and the summary (see the topic
//! table in [`super`]).

use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use aviary_proto::EpisodeRecord;
use aviary_proto::world::ObjectInfo;
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::math::{DQuat, quat_from_ypr};
use foxglove::Encode;
use foxglove::schemas::{
    CameraCalibration, Color, CompressedImage, CubePrimitive, CylinderPrimitive, FrameTransform,
    Grid, LinePrimitive, Point3, Pose, PoseInFrame, Quaternion, SceneEntity, SceneUpdate,
    SpherePrimitive, Timestamp, Vector3,
};
use mcap::records::MessageHeader;

use super::{EpisodeLogError, LoggedFrame, MapLayer, WORLD_FRAME};

/// The body frame (FLU).
pub const BODY_FRAME: &str = "base_link";
/// The camera's optical frame (x right, y down, z forward).
pub const CAMERA_FRAME: &str = "camera";

/// Nanoseconds of sim time `t` seconds (negative clamps to 0).
fn nanos(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

fn stamp(t: f64) -> Option<Timestamp> {
    let n = nanos(t);
    Some(Timestamp::new(
        u32::try_from(n / 1_000_000_000).unwrap_or(u32::MAX),
        (n % 1_000_000_000) as u32,
    ))
}

fn vec3(v: [f64; 3]) -> Option<Vector3> {
    Some(Vector3 {
        x: v[0],
        y: v[1],
        z: v[2],
    })
}

fn quat(q: DQuat) -> Option<Quaternion> {
    Some(Quaternion {
        x: q.x,
        y: q.y,
        z: q.z,
        w: q.w,
    })
}

fn pose(position: [f64; 3], q: DQuat) -> Option<Pose> {
    Some(Pose {
        position: vec3(position),
        orientation: quat(q),
    })
}

/// Rotation from the optical frame (x right, y down, z forward) to the body frame (FLU).
fn optical_to_body(tilt_down_rad: f64) -> DQuat {
    quat_from_ypr(0.0, tilt_down_rad, 0.0)
        * quat_from_ypr(
            -std::f64::consts::FRAC_PI_2,
            0.0,
            -std::f64::consts::FRAC_PI_2,
        )
}

fn colour_of(class: &str) -> Option<Color> {
    let (r, g, b, a) = match class {
        "landmark" => (0.24, 0.47, 1.0, 1.0),
        "trunk" => (0.63, 0.31, 0.08, 1.0),
        "canopy" => (0.08, 0.43, 0.08, 0.5),
        "leaves" => (0.24, 0.78, 0.24, 0.5),
        "fruit" => (1.0, 0.55, 0.0, 1.0),
        _ => (0.6, 0.6, 0.6, 1.0),
    };
    Some(Color { r, g, b, a })
}

/// One entity per object: fruit as spheres, canopies as spheres over their footprint, the rest
/// as upright cylinders from the ground to their top.
fn entity(o: &ObjectInfo) -> Option<SceneEntity> {
    let r = o.footprint_radius_m;
    let [x, y, z] = o.position;
    let mut e = SceneEntity {
        timestamp: stamp(0.0),
        frame_id: WORLD_FRAME.into(),
        id: format!("{}-{}", o.name, o.id),
        frame_locked: true,
        ..Default::default()
    };
    match o.class.as_str() {
        "ground" => return None,
        "fruit" => e.spheres.push(SpherePrimitive {
            pose: pose([x, y, z], DQuat::IDENTITY),
            size: vec3([2.0 * r, 2.0 * r, 2.0 * r]),
            color: colour_of(&o.class),
        }),
        "canopy" | "leaves" => e.spheres.push(SpherePrimitive {
            pose: pose([x, y, (o.top_m - r).max(r)], DQuat::IDENTITY),
            size: vec3([2.0 * r, 2.0 * r, 2.0 * r]),
            color: colour_of(&o.class),
        }),
        "landmark" if r <= 0.0 => e.cubes.push(CubePrimitive {
            pose: pose([x, y, 0.5 * o.top_m], DQuat::IDENTITY),
            size: vec3([0.2, 0.2, o.top_m]),
            color: colour_of(&o.class),
        }),
        _ => e.cylinders.push(CylinderPrimitive {
            pose: pose([x, y, 0.5 * o.top_m], DQuat::IDENTITY),
            size: vec3([2.0 * r, 2.0 * r, o.top_m.max(0.01)]),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: colour_of(&o.class),
        }),
    }
    Some(e)
}

fn line(id: &str, points: impl Iterator<Item = [f64; 3]>, color: (f64, f64, f64)) -> SceneEntity {
    SceneEntity {
        timestamp: stamp(0.0),
        frame_id: WORLD_FRAME.into(),
        id: id.into(),
        frame_locked: true,
        lines: vec![LinePrimitive {
            r#type: foxglove::schemas::line_primitive::Type::LineStrip as i32,
            pose: pose([0.0; 3], DQuat::IDENTITY),
            thickness: 3.0,
            scale_invariant: true,
            points: points.map(|[x, y, z]| Point3 { x, y, z }).collect(),
            color: Some(Color {
                r: color.0,
                g: color.1,
                b: color.2,
                a: 1.0,
            }),
            ..Default::default()
        }],
        ..Default::default()
    }
}

fn png(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, EpisodeLogError> {
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(rgb, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| EpisodeLogError::Encode {
            what: "PNG".into(),
            message: e.to_string(),
        })?;
    Ok(out)
}

use image::ImageEncoder;

/// The channels of one log and a sequence counter per channel.
struct Log<W: Write + Seek> {
    w: mcap::Writer<W>,
    channels: BTreeMap<&'static str, (u16, u32)>,
}

impl<W: Write + Seek> Log<W> {
    fn channel<T: Encode>(&mut self, topic: &'static str) -> Result<(), EpisodeLogError> {
        let schema = T::get_schema().ok_or_else(|| EpisodeLogError::Encode {
            what: topic.into(),
            message: "no schema".into(),
        })?;
        let sid = self
            .w
            .add_schema(&schema.name, &schema.encoding, &schema.data)?;
        let cid = self
            .w
            .add_channel(sid, topic, &T::get_message_encoding(), &BTreeMap::new())?;
        self.channels.insert(topic, (cid, 0));
        Ok(())
    }

    fn json_channel(&mut self, topic: &'static str) -> Result<(), EpisodeLogError> {
        let cid = self.w.add_channel(0, topic, "json", &BTreeMap::new())?;
        self.channels.insert(topic, (cid, 0));
        Ok(())
    }

    fn write_bytes(&mut self, topic: &str, t: f64, data: &[u8]) -> Result<(), EpisodeLogError> {
        let (cid, seq) = self
            .channels
            .get_mut(topic)
            .ok_or_else(|| EpisodeLogError::Mcap(format!("no channel {topic}")))?;
        *seq += 1;
        let header = MessageHeader {
            channel_id: *cid,
            sequence: *seq,
            log_time: nanos(t),
            publish_time: nanos(t),
        };
        self.w.write_to_known_channel(&header, data)?;
        Ok(())
    }

    fn write<T: Encode>(&mut self, topic: &str, t: f64, msg: &T) -> Result<(), EpisodeLogError>
    where
        T::Error: std::fmt::Display,
    {
        let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(256));
        msg.encode(&mut buf).map_err(|e| EpisodeLogError::Encode {
            what: topic.into(),
            message: e.to_string(),
        })?;
        self.write_bytes(topic, t, &buf)
    }

    fn write_json(
        &mut self,
        topic: &str,
        t: f64,
        v: &serde_json::Value,
    ) -> Result<(), EpisodeLogError> {
        self.write_bytes(topic, t, v.to_string().as_bytes())
    }
}

/// Message counts per topic of a written log.
pub type TopicCounts = BTreeMap<String, u64>;

/// Writes `record` and its `frames` (from [`super::render_frames`], may be empty) to `path`
/// as MCAP, through a temporary file renamed into place, so a crash never leaves a partial
/// log under the final name. Returns the message count per topic.
pub fn write_mcap(
    record: &EpisodeRecord,
    frames: &[LoggedFrame],
    vision: &VisionConfig,
    path: &Path,
) -> Result<TopicCounts, EpisodeLogError> {
    write_mcap_with_layers(record, frames, vision, &[], path)
}

/// [`write_mcap`] with map layers (e.g. PVN2's visitation distributions) as
/// `foxglove.Grid` channels, one per layer.
pub fn write_mcap_with_layers(
    record: &EpisodeRecord,
    frames: &[LoggedFrame],
    vision: &VisionConfig,
    layers: &[MapLayer],
    path: &Path,
) -> Result<TopicCounts, EpisodeLogError> {
    let extras = super::LogExtras {
        layers: layers.to_vec(),
        ..super::LogExtras::default()
    };
    write_mcap_with_extras(record, frames, vision, &extras, path)
}

/// [`write_mcap`] with map layers and JSON series (SuReAL's `/rl/reward`), one channel each.
pub fn write_mcap_with_extras(
    record: &EpisodeRecord,
    frames: &[LoggedFrame],
    vision: &VisionConfig,
    extras: &super::LogExtras,
    path: &Path,
) -> Result<TopicCounts, EpisodeLogError> {
    let io = |p: &Path| {
        let p = p.display().to_string();
        move |source| EpisodeLogError::Io { path: p, source }
    };
    let name = path.file_name().map_or_else(
        || "episode.mcap".into(),
        |n| n.to_string_lossy().into_owned(),
    );
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let file = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    let result = write_to(record, frames, vision, extras, BufWriter::new(file));
    match result {
        Ok((counts, file)) => {
            file.sync_all().map_err(io(&tmp))?;
            std::fs::rename(&tmp, path).map_err(io(path))?;
            Ok(counts)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn write_to(
    record: &EpisodeRecord,
    frames: &[LoggedFrame],
    vision: &VisionConfig,
    extras: &super::LogExtras,
    out: BufWriter<std::fs::File>,
) -> Result<(TopicCounts, std::fs::File), EpisodeLogError> {
    let layers = &extras.layers;
    let opts = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .library(concat!("aviary ", env!("CARGO_PKG_VERSION")));
    let mut log = Log {
        w: mcap::Writer::with_options(out, opts)?,
        channels: BTreeMap::new(),
    };
    log.channel::<CompressedImage>("/camera/image")?;
    log.channel::<CompressedImage>("/camera/mask")?;
    log.channel::<CameraCalibration>("/camera/calibration")?;
    log.channel::<FrameTransform>("/tf")?;
    log.channel::<PoseInFrame>("/drone/pose")?;
    log.channel::<SceneUpdate>("/world")?;
    log.json_channel("/actions")?;
    log.json_channel("/summary")?;
    let instruction = record.summary.instruction.clone();
    if instruction.is_some() {
        log.json_channel("/instruction")?;
    }
    for l in layers {
        log.channel::<Grid>(l.topic)?;
    }
    for s in &extras.series {
        log.json_channel(s.topic)?;
    }
    for s in &extras.images {
        log.channel::<CompressedImage>(s.topic)?;
    }

    write_scene(&mut log, record, instruction.as_deref())?;
    write_poses(&mut log, record, vision)?;
    write_frames(&mut log, frames, vision)?;
    write_extras(&mut log, extras)?;
    for a in &record.actions {
        log.write_json(
            "/actions",
            a.t,
            &serde_json::json!({ "t": a.t, "action": a.action }),
        )?;
    }
    let end = record.trajectory.last().map_or(0.0, |s| s.t);
    log.write_json(
        "/summary",
        end.max(record.summary.sim_time_s),
        &serde_json::to_value(&record.summary).map_err(|e| EpisodeLogError::Encode {
            what: "/summary".into(),
            message: e.to_string(),
        })?,
    )?;
    log.w.finish()?;
    let counts = log
        .channels
        .iter()
        .map(|(t, (_, n))| (t.to_string(), u64::from(*n)))
        .collect();
    let buf = log.w.into_inner();
    let file = buf.into_inner().map_err(|e| EpisodeLogError::Io {
        path: "episode log".into(),
        source: e.into_error(),
    })?;
    Ok((counts, file))
}

/// `/world` (the objects, the ground-truth and flown paths) and `/instruction`, at t = 0.
fn write_scene<W: Write + Seek>(
    log: &mut Log<W>,
    record: &EpisodeRecord,
    instruction: Option<&str>,
) -> Result<(), EpisodeLogError> {
    let mut entities: Vec<SceneEntity> = record.objects.iter().filter_map(entity).collect();
    if let Some(gt) = &record.ground_truth_path {
        let h = record
            .trajectory
            .first()
            .map_or(0.0, |s| s.pose.position[2]);
        entities.push(line(
            "ground-truth-path",
            gt.iter().map(|p| [p[0], p[1], h]),
            (0.1, 0.8, 0.1),
        ));
    }
    entities.push(line(
        "flown-path",
        record.trajectory.iter().map(|s| s.pose.position),
        (0.9, 0.1, 0.1),
    ));
    log.write(
        "/world",
        0.0,
        &SceneUpdate {
            deletions: vec![],
            entities,
        },
    )?;
    if let Some(text) = instruction {
        log.write_json("/instruction", 0.0, &serde_json::json!({ "text": text }))?;
    }
    Ok(())
}

/// `/tf` (the camera on the body, the body in the world) and `/drone/pose` at every step.
fn write_poses<W: Write + Seek>(
    log: &mut Log<W>,
    record: &EpisodeRecord,
    vision: &VisionConfig,
) -> Result<(), EpisodeLogError> {
    log.write(
        "/tf",
        0.0,
        &FrameTransform {
            timestamp: stamp(0.0),
            parent_frame_id: BODY_FRAME.into(),
            child_frame_id: CAMERA_FRAME.into(),
            translation: vec3(vision.mount.offset),
            rotation: quat(optical_to_body(vision.mount.tilt_down_rad)),
        },
    )?;
    for s in &record.trajectory {
        let q = quat_from_ypr(s.pose.yaw, s.pose.pitch, s.pose.roll);
        log.write(
            "/tf",
            s.t,
            &FrameTransform {
                timestamp: stamp(s.t),
                parent_frame_id: WORLD_FRAME.into(),
                child_frame_id: BODY_FRAME.into(),
                translation: vec3(s.pose.position),
                rotation: quat(q),
            },
        )?;
        log.write(
            "/drone/pose",
            s.t,
            &PoseInFrame {
                timestamp: stamp(s.t),
                frame_id: WORLD_FRAME.into(),
                pose: pose(s.pose.position, q),
            },
        )?;
    }
    Ok(())
}

/// Each frame's `/camera/calibration`, `/camera/image` and `/camera/mask`.
fn write_frames<W: Write + Seek>(
    log: &mut Log<W>,
    frames: &[LoggedFrame],
    vision: &VisionConfig,
) -> Result<(), EpisodeLogError> {
    let intr = vision.intrinsics;
    let (f, c) = (intr.focal(), intr.principal_point());
    for fr in frames {
        log.write(
            "/camera/calibration",
            fr.t,
            &CameraCalibration {
                timestamp: stamp(fr.t),
                frame_id: CAMERA_FRAME.into(),
                width: fr.width,
                height: fr.height,
                distortion_model: "plumb_bob".into(),
                d: vec![0.0; 5],
                k: vec![f, 0.0, c.x, 0.0, f, c.y, 0.0, 0.0, 1.0],
                r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: vec![f, 0.0, c.x, 0.0, 0.0, f, c.y, 0.0, 0.0, 0.0, 1.0, 0.0],
            },
        )?;
        for (topic, px) in [("/camera/image", &fr.rgb), ("/camera/mask", &fr.mask)] {
            log.write(
                topic,
                fr.t,
                &CompressedImage {
                    timestamp: stamp(fr.t),
                    frame_id: CAMERA_FRAME.into(),
                    data: png(fr.width, fr.height, px)?.into(),
                    format: "png".into(),
                },
            )?;
        }
    }
    Ok(())
}

/// The extra channels: map layers as grids, JSON series, image series.
fn write_extras<W: Write + Seek>(
    log: &mut Log<W>,
    extras: &super::LogExtras,
) -> Result<(), EpisodeLogError> {
    for l in &extras.layers {
        for (t, values) in &l.frames {
            log.write(l.topic, *t, &l.grid(values, stamp(*t)))?;
        }
    }
    for s in &extras.series {
        for (t, v) in &s.frames {
            log.write_json(s.topic, *t, v)?;
        }
    }
    for s in &extras.images {
        for (t, px) in &s.frames {
            log.write(
                s.topic,
                *t,
                &CompressedImage {
                    timestamp: stamp(*t),
                    frame_id: CAMERA_FRAME.into(),
                    data: png(s.width, s.height, px)?.into(),
                    format: "png".into(),
                },
            )?;
        }
    }
    Ok(())
}
