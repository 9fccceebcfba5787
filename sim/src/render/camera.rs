//! Pinhole cameras and the projection the renderer uses. Learners call the same functions
//! (e.g. to project masks onto the ground plane), so a point projects to the pixel where it
//! is drawn.
//!
//! Pixel coordinates: `u` to the right, `v` down, origin at the top-left corner of the image;
//! pixel `(i, j)` covers `[i, i+1) x [j, j+1)` and its centre is `(i + 0.5, j + 0.5)`.
//! The camera frame is FLU like the body: `x` is the optical axis.

use serde::{Deserialize, Serialize};

use crate::math::{DMat3, DQuat, DVec2, DVec3};

/// Image size and field of view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Intrinsics {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Horizontal field of view, radians.
    pub hfov_rad: f64,
}

impl Default for Intrinsics {
    /// drif's camera: 128 x 96 at 84 degrees.
    fn default() -> Self {
        Self {
            width: 128,
            height: 96,
            hfov_rad: 84f64.to_radians(),
        }
    }
}

impl Intrinsics {
    /// Focal length in pixels (square pixels: the same horizontally and vertically).
    pub fn focal(&self) -> f64 {
        0.5 * self.width as f64 / (0.5 * self.hfov_rad).tan()
    }

    /// Principal point, pixels (the image centre).
    pub fn principal_point(&self) -> DVec2 {
        DVec2::new(0.5 * self.width as f64, 0.5 * self.height as f64)
    }

    /// Vertical field of view, radians.
    pub fn vfov_rad(&self) -> f64 {
        2.0 * (0.5 * self.height as f64 / self.focal()).atan()
    }
}

/// Where the camera sits on the body: offset in the body frame and a downward tilt.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Mount {
    /// Camera position in the body frame (FLU), metres.
    #[schema(value_type = Vec<f64>, min_items = 3, max_items = 3)]
    pub offset: [f64; 3],
    /// Rotation of the optical axis below the body's x axis, radians (positive tilts down).
    pub tilt_down_rad: f64,
}

impl Default for Mount {
    fn default() -> Self {
        Self {
            offset: [0.1, 0.0, 0.0],
            tilt_down_rad: 0.0,
        }
    }
}

/// How the camera maps points to pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// A pinhole camera.
    Perspective,
    /// An orthographic camera showing `width_m` metres across the image.
    Orthographic {
        /// Ground width covered by the image, metres.
        width_m: f64,
    },
}

/// A camera placed in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Image size and field of view.
    pub intrinsics: Intrinsics,
    /// Optical centre, world frame.
    pub position: DVec3,
    /// Rotation from the camera frame (FLU) to the world.
    pub rotation: DQuat,
    /// Pinhole or orthographic.
    pub projection: Projection,
    /// Near clipping distance, metres.
    pub near: f64,
    /// Far clipping distance, metres.
    pub far: f64,
}

impl Camera {
    /// A body-mounted pinhole camera for a body at `position` with `attitude`.
    pub fn on_body(
        intrinsics: Intrinsics,
        mount: &Mount,
        position: DVec3,
        attitude: DQuat,
    ) -> Self {
        let rotation = attitude * DQuat::from_rotation_y(mount.tilt_down_rad);
        Self {
            intrinsics,
            position: position + attitude * DVec3::from_array(mount.offset),
            rotation,
            projection: Projection::Perspective,
            near: 0.05,
            far: 200.0,
        }
    }

    /// A pinhole camera at `position` looking along yaw and pitch (pitch positive down).
    pub fn looking(intrinsics: Intrinsics, position: DVec3, yaw: f64, pitch: f64) -> Self {
        Self {
            intrinsics,
            position,
            rotation: DQuat::from_rotation_z(yaw) * DQuat::from_rotation_y(pitch),
            projection: Projection::Perspective,
            near: 0.05,
            far: 200.0,
        }
    }

    /// An orthographic camera looking straight down at the rectangle `[min, max]` from
    /// `height` metres; image up is world north (+y), image right is east (+x).
    pub fn top_down(width: u32, min: DVec2, max: DVec2, height: f64) -> Self {
        let size = max - min;
        let aspect = size.y / size.x;
        let centre = (min + max) * 0.5;
        // Optical axis -z; camera y (image left) = world -x, camera z (image up) = world +y.
        let rot = DMat3::from_cols(DVec3::NEG_Z, DVec3::NEG_X, DVec3::Y);
        Self {
            intrinsics: Intrinsics {
                width,
                height: ((width as f64) * aspect).round().max(1.0) as u32,
                hfov_rad: 1.0,
            },
            position: DVec3::new(centre.x, centre.y, height),
            rotation: DQuat::from_mat3(&rot),
            projection: Projection::Orthographic { width_m: size.x },
            near: 0.01,
            far: height + 10.0,
        }
    }

    /// A world point in the camera frame.
    pub fn to_camera(&self, p: DVec3) -> DVec3 {
        self.rotation.inverse() * (p - self.position)
    }

    /// Pixel coordinates `(u, v)` and planar depth (metres along the optical axis) of a world
    /// point; `None` behind the camera.
    pub fn project(&self, p: DVec3) -> Option<(DVec2, f64)> {
        let c = self.to_camera(p);
        let pp = self.intrinsics.principal_point();
        match self.projection {
            Projection::Perspective => {
                if c.x <= 1e-9 {
                    return None;
                }
                let f = self.intrinsics.focal();
                Some((DVec2::new(pp.x - f * c.y / c.x, pp.y - f * c.z / c.x), c.x))
            }
            Projection::Orthographic { width_m } => {
                let k = self.intrinsics.width as f64 / width_m;
                Some((DVec2::new(pp.x - k * c.y, pp.y - k * c.z), c.x))
            }
        }
    }

    /// Unit direction (world frame) of the ray through pixel coordinates `(u, v)`
    /// (perspective cameras).
    pub fn pixel_ray(&self, uv: DVec2) -> DVec3 {
        let pp = self.intrinsics.principal_point();
        let f = self.intrinsics.focal();
        let c = DVec3::new(1.0, -(uv.x - pp.x) / f, -(uv.y - pp.y) / f);
        (self.rotation * c).normalize()
    }

    /// Unit optical axis in the world frame.
    pub fn forward(&self) -> DVec3 {
        self.rotation * DVec3::X
    }

    /// The clip-space matrix the renderer uses (column-major, world to clip; depth 0..1).
    /// It encodes exactly [`Camera::project`].
    pub fn view_projection(&self) -> [[f32; 4]; 4] {
        let (w, h) = (self.intrinsics.width as f64, self.intrinsics.height as f64);
        let pp = self.intrinsics.principal_point();
        let (n, fa) = (self.near, self.far);
        // Rows of the projection acting on camera-frame (x, y, z, 1).
        let proj: [[f64; 4]; 4] = match self.projection {
            Projection::Perspective => {
                let f = self.intrinsics.focal();
                [
                    [2.0 * pp.x / w - 1.0, -2.0 * f / w, 0.0, 0.0],
                    [1.0 - 2.0 * pp.y / h, 0.0, 2.0 * f / h, 0.0],
                    [fa / (fa - n), 0.0, 0.0, -fa * n / (fa - n)],
                    [1.0, 0.0, 0.0, 0.0],
                ]
            }
            Projection::Orthographic { width_m } => {
                let k = w / width_m;
                [
                    [0.0, -2.0 * k / w, 0.0, 2.0 * pp.x / w - 1.0],
                    [0.0, 0.0, 2.0 * k / h, 1.0 - 2.0 * pp.y / h],
                    [1.0 / (fa - n), 0.0, 0.0, -n / (fa - n)],
                    [0.0, 0.0, 0.0, 1.0],
                ]
            }
        };
        // World to camera: c = R^T (p - t).
        let rt = DMat3::from_quat(self.rotation.inverse());
        let t = -(rt * self.position);
        let view: [[f64; 4]; 4] = [
            [rt.x_axis.x, rt.y_axis.x, rt.z_axis.x, t.x],
            [rt.x_axis.y, rt.y_axis.y, rt.z_axis.y, t.y],
            [rt.x_axis.z, rt.y_axis.z, rt.z_axis.z, t.z],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let mut out = [[0f32; 4]; 4];
        for (col, out_col) in out.iter_mut().enumerate() {
            for (row, v) in out_col.iter_mut().enumerate() {
                let s: f64 = (0..4).map(|k| proj[row][k] * view[k][col]).sum();
                *v = s as f32;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip(m: &[[f32; 4]; 4], p: DVec3) -> [f64; 4] {
        let v = [p.x, p.y, p.z, 1.0];
        let mut out = [0.0; 4];
        for (row, o) in out.iter_mut().enumerate() {
            *o = (0..4).map(|c| m[c][row] as f64 * v[c]).sum();
        }
        out
    }

    #[test]
    fn matrix_and_projection_agree() {
        let cam = Camera::looking(Intrinsics::default(), DVec3::new(1.0, 2.0, 1.5), 0.7, 0.2);
        let m = cam.view_projection();
        for p in [
            DVec3::new(3.0, 4.0, 1.0),
            DVec3::new(2.5, 3.5, 2.0),
            DVec3::new(4.0, 2.5, 0.5),
        ] {
            let (uv, depth) = cam.project(p).expect("in front");
            let c = clip(&m, p);
            let ndc = (c[0] / c[3], c[1] / c[3]);
            let (u, v) = ((ndc.0 + 1.0) * 64.0, (1.0 - ndc.1) * 48.0);
            assert!(
                (u - uv.x).abs() < 1e-3 && (v - uv.y).abs() < 1e-3,
                "{u},{v} vs {uv:?}"
            );
            assert!((c[3] - depth).abs() < 1e-4);
            // The pixel ray through the projection passes through the point.
            let ray = cam.pixel_ray(uv);
            let along = (p - cam.position).normalize();
            assert!((ray - along).length() < 1e-9);
        }
    }

    #[test]
    fn the_optical_axis_hits_the_image_centre_and_left_is_left() {
        let cam = Camera::looking(Intrinsics::default(), DVec3::ZERO, 0.0, 0.0);
        let (uv, d) = cam.project(DVec3::new(5.0, 0.0, 0.0)).expect("front");
        assert_eq!((uv.x, uv.y, d), (64.0, 48.0, 5.0));
        let (uv, _) = cam.project(DVec3::new(5.0, 1.0, 1.0)).expect("front");
        assert!(uv.x < 64.0 && uv.y < 48.0, "left and up: {uv:?}");
        assert!((Intrinsics::default().focal() - 64.0 / 42f64.to_radians().tan()).abs() < 1e-12);
    }

    #[test]
    fn top_down_maps_north_up_and_east_right() {
        let cam = Camera::top_down(200, DVec2::ZERO, DVec2::new(4.0, 2.0), 10.0);
        assert_eq!(cam.intrinsics.height, 100);
        let (a, _) = cam.project(DVec3::new(0.0, 2.0, 0.0)).expect("ortho");
        assert!(a.length() < 1e-9, "north-west corner at the origin: {a:?}");
        let (b, _) = cam.project(DVec3::new(4.0, 0.0, 0.0)).expect("ortho");
        assert!((b - DVec2::new(200.0, 100.0)).length() < 1e-9);
        let m = cam.view_projection();
        let c = clip(&m, DVec3::new(4.0, 0.0, 0.0));
        assert!((c[0] - 1.0).abs() < 1e-6 && (c[1] + 1.0).abs() < 1e-6);
    }
}
