//! Unit meshes of the world's primitives. Every box, cylinder and cone part of a world is one
//! instance of one of these, scaled, rotated about z and translated: the mesh comes from the
//! same primitive (and dimensions) as the part's collider. Spheres need no mesh: the renderer
//! ray-traces them exactly on camera-facing quads.

use bytemuck::{Pod, Zeroable};

/// A mesh vertex in the primitive's unit frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct MeshVertex {
    /// Position.
    pub position: [f32; 3],
    /// Unit normal.
    pub normal: [f32; 3],
}

/// The unit meshes, in the order of [`MeshKind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MeshKind {
    /// `[-1, 1]^3`.
    Cube = 0,
    /// Radius 1, `z` in `[-1, 1]`.
    Cylinder = 1,
    /// Base radius 1 at `z = -1`, apex at `z = 1`.
    Cone = 2,
}

/// Number of mesh kinds.
pub const MESH_KINDS: usize = 3;

/// Vertices and triangle indices of one mesh.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    /// Vertices.
    pub vertices: Vec<MeshVertex>,
    /// Triangles, counter-clockwise seen from outside.
    pub indices: Vec<u32>,
}

impl Mesh {
    fn push(&mut self, p: [f32; 3], n: [f32; 3]) -> u32 {
        self.vertices.push(MeshVertex {
            position: p,
            normal: n,
        });
        self.vertices.len() as u32 - 1
    }

    fn tri(&mut self, a: u32, b: u32, c: u32) {
        self.indices.extend_from_slice(&[a, b, c]);
    }
}

/// The unit cube with flat faces.
pub fn cube() -> Mesh {
    let mut m = Mesh::default();
    // (normal axis, sign)
    for axis in 0..3 {
        for sign in [1.0f32, -1.0] {
            let mut n = [0.0; 3];
            n[axis] = sign;
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let corner = |a: f32, b: f32| {
                let mut p = [0.0; 3];
                p[axis] = sign;
                p[u] = a;
                p[v] = b;
                p
            };
            let q = [
                corner(-1.0, -1.0),
                corner(1.0, -1.0),
                corner(1.0, 1.0),
                corner(-1.0, 1.0),
            ];
            let i: Vec<u32> = q.iter().map(|p| m.push(*p, n)).collect();
            if sign > 0.0 {
                m.tri(i[0], i[1], i[2]);
                m.tri(i[0], i[2], i[3]);
            } else {
                m.tri(i[0], i[2], i[1]);
                m.tri(i[0], i[3], i[2]);
            }
        }
    }
    m
}

const SEGMENTS: usize = 20;

/// The unit cylinder (smooth side, flat caps).
pub fn cylinder() -> Mesh {
    let mut m = Mesh::default();
    for k in 0..SEGMENTS {
        let a0 = std::f32::consts::TAU * k as f32 / SEGMENTS as f32;
        let a1 = std::f32::consts::TAU * (k + 1) as f32 / SEGMENTS as f32;
        let (c0, s0, c1, s1) = (a0.cos(), a0.sin(), a1.cos(), a1.sin());
        let b0 = m.push([c0, s0, -1.0], [c0, s0, 0.0]);
        let b1 = m.push([c1, s1, -1.0], [c1, s1, 0.0]);
        let t0 = m.push([c0, s0, 1.0], [c0, s0, 0.0]);
        let t1 = m.push([c1, s1, 1.0], [c1, s1, 0.0]);
        m.tri(b0, b1, t1);
        m.tri(b0, t1, t0);
        let top = m.push([0.0, 0.0, 1.0], [0.0, 0.0, 1.0]);
        let e0 = m.push([c0, s0, 1.0], [0.0, 0.0, 1.0]);
        let e1 = m.push([c1, s1, 1.0], [0.0, 0.0, 1.0]);
        m.tri(top, e0, e1);
        let bot = m.push([0.0, 0.0, -1.0], [0.0, 0.0, -1.0]);
        let f0 = m.push([c0, s0, -1.0], [0.0, 0.0, -1.0]);
        let f1 = m.push([c1, s1, -1.0], [0.0, 0.0, -1.0]);
        m.tri(bot, f1, f0);
    }
    m
}

/// The unit cone (smooth side, flat base).
pub fn cone() -> Mesh {
    let mut m = Mesh::default();
    // Side normals lean up: the side rises 2 over a run of 1.
    let k = 1.0 / 5f32.sqrt();
    for s in 0..SEGMENTS {
        let a0 = std::f32::consts::TAU * s as f32 / SEGMENTS as f32;
        let a1 = std::f32::consts::TAU * (s + 1) as f32 / SEGMENTS as f32;
        let am = 0.5 * (a0 + a1);
        let (c0, s0, c1, s1) = (a0.cos(), a0.sin(), a1.cos(), a1.sin());
        let b0 = m.push([c0, s0, -1.0], [2.0 * k * c0, 2.0 * k * s0, k]);
        let b1 = m.push([c1, s1, -1.0], [2.0 * k * c1, 2.0 * k * s1, k]);
        let apex = m.push([0.0, 0.0, 1.0], [2.0 * k * am.cos(), 2.0 * k * am.sin(), k]);
        m.tri(b0, b1, apex);
        let bot = m.push([0.0, 0.0, -1.0], [0.0, 0.0, -1.0]);
        let f0 = m.push([c0, s0, -1.0], [0.0, 0.0, -1.0]);
        let f1 = m.push([c1, s1, -1.0], [0.0, 0.0, -1.0]);
        m.tri(bot, f1, f0);
    }
    m
}

/// All unit meshes in [`MeshKind`] order.
pub fn unit_meshes() -> [Mesh; MESH_KINDS] {
    [cube(), cylinder(), cone()]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Signed volume by the divergence theorem: positive for outward-facing triangles.
    fn volume(m: &Mesh) -> f64 {
        m.indices
            .chunks(3)
            .map(|t| {
                let [a, b, c] =
                    [t[0], t[1], t[2]].map(|i| m.vertices[i as usize].position.map(f64::from));
                let cross = [
                    a[1] * b[2] - a[2] * b[1],
                    a[2] * b[0] - a[0] * b[2],
                    a[0] * b[1] - a[1] * b[0],
                ];
                (cross[0] * c[0] + cross[1] * c[1] + cross[2] * c[2]) / 6.0
            })
            .sum()
    }

    #[test]
    fn meshes_are_closed_outward_and_the_right_size() {
        let polygon = |n: f64| 0.5 * n * (std::f64::consts::TAU / n).sin();
        assert!((volume(&cube()) - 8.0).abs() < 1e-5);
        assert!((volume(&cylinder()) - 2.0 * polygon(SEGMENTS as f64)).abs() < 1e-4);
        assert!((volume(&cone()) - 2.0 * polygon(SEGMENTS as f64) / 3.0).abs() < 1e-4);
    }
}
