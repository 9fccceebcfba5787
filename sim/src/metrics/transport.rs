//! Exact optimal transport (earth mover's distance with Euclidean ground distance) between two
//! weighted point sets, by the transportation simplex: a spanning-tree basis, duals from the
//! tree, block pricing of the non-basic cells and cycle pivots. Used for histograms on map
//! grids (SuReAL's visitation and stop rewards, whose masses are arbitrary reals, so the
//! integer flows of [`super::emd`] do not apply).
//!
//! Mass two sets share at one location stays there (for a metric ground cost some optimal
//! plan leaves it in place), so [`grid_emd`] transports only the difference of the two
//! histograms, which keeps the problem small when they overlap.

use crate::math::DVec2;

/// The result of a transport problem.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transport {
    /// Total cost of the plan: mass x distance, in the points' units.
    pub cost: f64,
    /// Whether the plan was proven optimal (false only if the pivot limit was hit; the cost is
    /// then that of a feasible plan, an upper bound).
    pub optimal: bool,
    /// Simplex pivots taken.
    pub pivots: usize,
}

/// Minimum-cost transport of `mass_a` at `a` onto `mass_b` at `b` (non-negative masses; each
/// side is scaled to total 1, so the cost is the 1-Wasserstein distance between the two
/// normalised measures). Zero when either side has no mass.
pub fn transport(a: &[DVec2], mass_a: &[f64], b: &[DVec2], mass_b: &[f64]) -> Transport {
    let keep = |pts: &[DVec2], m: &[f64]| -> (Vec<DVec2>, Vec<f64>) {
        let total: f64 = m.iter().filter(|v| v.is_finite() && **v > 0.0).sum();
        pts.iter()
            .zip(m)
            .filter(|(_, v)| v.is_finite() && **v > 0.0)
            .map(|(p, v)| (*p, v / total))
            .unzip()
    };
    let (pa, ma) = keep(a, mass_a);
    let (pb, mb) = keep(b, mass_b);
    if pa.is_empty() || pb.is_empty() {
        return Transport {
            cost: 0.0,
            optimal: true,
            pivots: 0,
        };
    }
    Simplex::new(&pa, ma, &pb, mb).solve()
}

/// Earth mover's distance, metres, between two histograms over the cells of a square grid
/// (`cells x cells`, row-major, `cell_m` metres per cell; cell `(r, c)` centred at
/// `((c + 0.5) cell_m, (r + 0.5) cell_m)`). Each histogram is normalised to total 1; `None`
/// when either has no mass.
pub fn grid_emd(p: &[f32], q: &[f32], cells: usize, cell_m: f64) -> Option<Transport> {
    let n = cells * cells;
    let total = |h: &[f32]| -> f64 {
        h.iter()
            .take(n)
            .filter(|v| v.is_finite() && **v > 0.0)
            .map(|v| f64::from(*v))
            .sum()
    };
    let (tp, tq) = (total(p), total(q));
    if tp <= 0.0 || tq <= 0.0 {
        return None;
    }
    let centre = |k: usize| {
        DVec2::new(
            ((k % cells) as f64 + 0.5) * cell_m,
            ((k / cells) as f64 + 0.5) * cell_m,
        )
    };
    let clean = |v: f32, t: f64| {
        if v.is_finite() && v > 0.0 {
            f64::from(v) / t
        } else {
            0.0
        }
    };
    let (mut a, mut ma, mut b, mut mb) = (vec![], vec![], vec![], vec![]);
    for k in 0..n {
        let d = clean(p.get(k).copied().unwrap_or(0.0), tp)
            - clean(q.get(k).copied().unwrap_or(0.0), tq);
        if d > 0.0 {
            a.push(centre(k));
            ma.push(d);
        } else if d < 0.0 {
            b.push(centre(k));
            mb.push(-d);
        }
    }
    let moved: f64 = ma.iter().sum();
    if a.is_empty() || b.is_empty() || moved <= 0.0 {
        return Some(Transport {
            cost: 0.0,
            optimal: true,
            pivots: 0,
        });
    }
    // The difference's two sides each carry `moved` of the unit mass: its plan's cost is
    // the whole distance (the shared mass stays in place for free).
    Some(Simplex::new(&a, ma, &b, mb).solve())
}

/// A basic cell (arc) of the spanning tree: row `i`, column `j`, its flow.
#[derive(Debug, Clone, Copy)]
struct Arc {
    i: usize,
    j: usize,
    flow: f64,
}

/// The transportation simplex over rows (sources) `0..m` and columns (sinks) `0..n`; tree
/// nodes are rows `0..m` and columns `m..m + n`.
struct Simplex {
    m: usize,
    n: usize,
    cost: Vec<f64>,
    arcs: Vec<Arc>,
    /// Tree arcs at each node.
    adjacent: Vec<Vec<usize>>,
    /// Whether cell `i * n + j` is basic.
    basic: Vec<bool>,
    parent: Vec<usize>,
    parent_arc: Vec<usize>,
    depth: Vec<usize>,
    /// Duals: `dual[i]` = u_i for rows, `dual[m + j]` = v_j for columns.
    dual: Vec<f64>,
}

const NONE: usize = usize::MAX;

impl Simplex {
    /// The problem with a north-west-corner starting basis (m + n - 1 arcs, degenerate ones
    /// included, always a spanning tree).
    fn new(a: &[DVec2], mut ma: Vec<f64>, b: &[DVec2], mut mb: Vec<f64>) -> Self {
        let (m, n) = (a.len(), b.len());
        let mut cost = Vec::with_capacity(m * n);
        for p in a {
            cost.extend(b.iter().map(|q| (*p - *q).length()));
        }
        let mut arcs = Vec::with_capacity(m + n - 1);
        let (mut i, mut j) = (0, 0);
        loop {
            let x = ma[i].min(mb[j]);
            arcs.push(Arc { i, j, flow: x });
            ma[i] -= x;
            mb[j] -= x;
            if i == m - 1 && j == n - 1 {
                break;
            }
            // Move past whichever side is used up (rows first on a tie, giving a degenerate
            // zero arc next: the tree must have m + n - 1 arcs).
            if (ma[i] <= mb[j] && i < m - 1) || j == n - 1 {
                i += 1;
            } else {
                j += 1;
            }
        }
        let mut s = Self {
            m,
            n,
            cost,
            basic: vec![false; m * n],
            adjacent: vec![Vec::new(); m + n],
            parent: vec![NONE; m + n],
            parent_arc: vec![NONE; m + n],
            depth: vec![0; m + n],
            dual: vec![0.0; m + n],
            arcs,
        };
        for (k, arc) in s.arcs.iter().enumerate() {
            s.basic[arc.i * n + arc.j] = true;
            s.adjacent[arc.i].push(k);
            s.adjacent[m + arc.j].push(k);
        }
        s.rebuild_tree();
        s
    }

    fn other_end(&self, arc: usize, node: usize) -> usize {
        let a = self.arcs[arc];
        if node == a.i { self.m + a.j } else { a.i }
    }

    /// Parents, depths and duals from the tree arcs, rooted at row 0 (u_0 = 0).
    fn rebuild_tree(&mut self) {
        self.parent.fill(NONE);
        self.parent[0] = 0;
        self.parent_arc[0] = NONE;
        self.depth[0] = 0;
        self.dual[0] = 0.0;
        self.hang_below(0);
    }

    /// Hangs `start` under `parent` through tree arc `arc` and recomputes the parents, depths
    /// and duals of everything below it (the subtree a pivot moved; the rest is unchanged).
    fn reroot(&mut self, start: usize, parent: usize, arc: usize) {
        self.parent[start] = parent;
        self.parent_arc[start] = arc;
        self.depth[start] = self.depth[parent] + 1;
        let a = self.arcs[arc];
        self.dual[start] = self.cost[a.i * self.n + a.j] - self.dual[parent];
        self.hang_below(start);
    }

    /// Sets parents, depths and duals below `top` from the tree arcs (depth-first), given
    /// `top`'s own.
    fn hang_below(&mut self, top: usize) {
        let mut stack = vec![top];
        while let Some(node) = stack.pop() {
            for k in 0..self.adjacent[node].len() {
                let arc = self.adjacent[node][k];
                if arc == self.parent_arc[node] {
                    continue;
                }
                let child = self.other_end(arc, node);
                self.parent[child] = node;
                self.parent_arc[child] = arc;
                self.depth[child] = self.depth[node] + 1;
                let a = self.arcs[arc];
                let c = self.cost[a.i * self.n + a.j];
                // u_i + v_j = c_ij on every tree arc.
                self.dual[child] = c - self.dual[node];
                stack.push(child);
            }
        }
    }

    /// The tree arcs on the path from `node` up to (not past) `stop`, nearest first.
    fn climb(&self, mut node: usize, stop: usize, out: &mut Vec<usize>) {
        while node != stop {
            out.push(self.parent_arc[node]);
            node = self.parent[node];
        }
    }

    /// The lowest common ancestor of two nodes.
    fn meet(&self, mut x: usize, mut y: usize) -> usize {
        while self.depth[x] > self.depth[y] {
            x = self.parent[x];
        }
        while self.depth[y] > self.depth[x] {
            y = self.parent[y];
        }
        while x != y {
            x = self.parent[x];
            y = self.parent[y];
        }
        x
    }

    /// The non-basic cell with the most negative reduced cost in the first block (scanning
    /// cyclically from `*cursor`) that has one, or `None` when no cell has one.
    fn price(&self, cursor: &mut usize, block: usize, tol: f64) -> Option<(usize, usize)> {
        let total = self.m * self.n;
        let mut best: Option<(usize, f64)> = None;
        let mut scanned = 0;
        while scanned < total {
            let end = (scanned + block).min(total);
            for _ in scanned..end {
                let k = *cursor;
                *cursor = if k + 1 == total { 0 } else { k + 1 };
                if self.basic[k] {
                    continue;
                }
                let (i, j) = (k / self.n, k % self.n);
                let r = self.cost[k] - self.dual[i] - self.dual[self.m + j];
                if r < -tol && best.is_none_or(|(_, b)| r < b) {
                    best = Some((k, r));
                }
            }
            scanned = end;
            if best.is_some() {
                break;
            }
        }
        best.map(|(k, _)| (k / self.n, k % self.n))
    }

    fn solve(mut self) -> Transport {
        let total = self.m * self.n;
        let block = ((total as f64).sqrt() as usize).max(64).min(total.max(1));
        let max_cost = self.cost.iter().copied().fold(0.0f64, f64::max);
        let tol = 1e-12 * max_cost.max(1e-300);
        let limit = 50 * (self.m + self.n) * ((total as f64).log2() as usize + 1) + 1000;
        let mut cursor = 0;
        let mut pivots = 0;
        let mut optimal = true;
        let (mut up_i, mut up_j) = (Vec::new(), Vec::new());
        while let Some((i, j)) = self.price(&mut cursor, block, tol) {
            if pivots == limit {
                optimal = false;
                break;
            }
            pivots += 1;
            // The cycle: entering arc (i, j), then the tree path from column j to row i.
            let (ni, nj) = (i, self.m + j);
            let top = self.meet(ni, nj);
            up_i.clear();
            up_j.clear();
            self.climb(nj, top, &mut up_j);
            self.climb(ni, top, &mut up_i);
            // The k-th arc from either end (1-based) loses flow when k is odd.
            let minus = |k: usize| k.is_multiple_of(2);
            let mut theta = f64::INFINITY;
            let mut leaving = NONE;
            for path in [&up_j, &up_i] {
                for (k, &arc) in path.iter().enumerate() {
                    if minus(k) && self.arcs[arc].flow < theta {
                        theta = self.arcs[arc].flow;
                        leaving = arc;
                    }
                }
            }
            if leaving == NONE {
                // Cannot happen on a spanning tree; stop with the feasible plan rather
                // than loop.
                optimal = false;
                break;
            }
            for path in [&up_j, &up_i] {
                for (k, &arc) in path.iter().enumerate() {
                    if minus(k) {
                        self.arcs[arc].flow -= theta;
                    } else {
                        self.arcs[arc].flow += theta;
                    }
                }
            }
            // The side of the cycle the leaving arc was on is the subtree that gets re-hung:
            // its endpoint of the entering arc goes below the other endpoint.
            let (start, attach) = if up_i.contains(&leaving) {
                (ni, nj)
            } else {
                (nj, ni)
            };
            // The entering arc takes the leaving arc's slot.
            let old = self.arcs[leaving];
            self.basic[old.i * self.n + old.j] = false;
            for node in [old.i, self.m + old.j] {
                self.adjacent[node].retain(|&a| a != leaving);
            }
            self.arcs[leaving] = Arc { i, j, flow: theta };
            self.basic[i * self.n + j] = true;
            self.adjacent[ni].push(leaving);
            self.adjacent[nj].push(leaving);
            self.reroot(start, attach, leaving);
        }
        let cost = self
            .arcs
            .iter()
            .map(|a| a.flow.max(0.0) * self.cost[a.i * self.n + a.j])
            .sum();
        Transport {
            cost,
            optimal,
            pivots,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::emd::earth_movers_distance;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    /// On a line, W1 is the integral of the difference of the two cumulative distributions.
    #[test]
    fn matches_the_closed_form_on_a_line() {
        let mut seed = 7;
        for _ in 0..20 {
            let cells = 40;
            let p: Vec<f32> = (0..cells)
                .map(|_| (lcg(&mut seed) as f32).powi(3))
                .collect();
            let q: Vec<f32> = (0..cells)
                .map(|_| (lcg(&mut seed) as f32).powi(3))
                .collect();
            let pts: Vec<DVec2> = (0..cells)
                .map(|k| DVec2::new(k as f64 * 0.25, 0.0))
                .collect();
            let mp: Vec<f64> = p.iter().map(|v| f64::from(*v)).collect();
            let mq: Vec<f64> = q.iter().map(|v| f64::from(*v)).collect();
            let t = transport(&pts, &mp, &pts, &mq);
            let (sp, sq) = (mp.iter().sum::<f64>(), mq.iter().sum::<f64>());
            let (mut fp, mut fq, mut want) = (0.0, 0.0, 0.0);
            for k in 0..cells - 1 {
                fp += mp[k] / sp;
                fq += mq[k] / sq;
                want += (fp - fq).abs() * 0.25;
            }
            assert!(t.optimal);
            assert!((t.cost - want).abs() < 1e-9, "{} vs {want}", t.cost);
        }
    }

    /// Uniform clouds: the same as the integer min-cost flow of `emd`.
    #[test]
    fn matches_the_integer_flow_on_uniform_clouds() {
        let mut seed = 3;
        for (na, nb) in [(5, 7), (12, 9), (20, 20), (1, 6)] {
            let cloud = |n: usize, seed: &mut u64| -> Vec<DVec2> {
                (0..n)
                    .map(|_| DVec2::new(lcg(seed) * 5.0, lcg(seed) * 3.0))
                    .collect()
            };
            let (a, b) = (cloud(na, &mut seed), cloud(nb, &mut seed));
            let t = transport(&a, &vec![1.0; na], &b, &vec![1.0; nb]);
            let want = earth_movers_distance(&a, &b);
            assert!(t.optimal);
            assert!(
                (t.cost - want).abs() < 1e-9,
                "{na}x{nb}: {} vs {want}",
                t.cost
            );
        }
    }

    /// Weighted 2-D sets with integer masses: the same as the integer flow over the clouds
    /// that repeat each point by its mass.
    #[test]
    fn matches_the_integer_flow_on_weighted_planar_sets() {
        let mut seed = 5;
        for (na, nb) in [(6, 9), (15, 11)] {
            let mut set = |n: usize| -> (Vec<DVec2>, Vec<f64>, Vec<DVec2>) {
                let mut pts = Vec::new();
                let mut mass = Vec::new();
                let mut repeated = Vec::new();
                for _ in 0..n {
                    let p = DVec2::new(lcg(&mut seed) * 4.0, lcg(&mut seed) * 4.0);
                    let k = 1 + (lcg(&mut seed) * 3.0) as usize;
                    pts.push(p);
                    mass.push(k as f64);
                    repeated.extend(std::iter::repeat_n(p, k));
                }
                (pts, mass, repeated)
            };
            let (a, ma, ra) = set(na);
            let (b, mb, rb) = set(nb);
            let t = transport(&a, &ma, &b, &mb);
            let want = earth_movers_distance(&ra, &rb);
            assert!(t.optimal);
            assert!((t.cost - want).abs() < 1e-9, "{} vs {want}", t.cost);
        }
    }

    #[test]
    fn grid_histograms_hand_computed() -> Result<(), String> {
        // Half the mass moves 3 cells (0.75 m) right, the other half stays: 0.375 m.
        let cells = 8;
        let mut p = vec![0.0f32; 64];
        let mut q = vec![0.0f32; 64];
        p[2 * cells + 1] = 0.5;
        p[5 * cells + 5] = 0.5;
        q[2 * cells + 4] = 0.5;
        q[5 * cells + 5] = 0.5;
        let t = grid_emd(&p, &q, cells, 0.25).ok_or("no mass")?;
        assert!((t.cost - 0.375).abs() < 1e-12, "{t:?}");
        // Identical histograms cost nothing; scaling either changes nothing.
        let same = grid_emd(
            &p,
            &p.iter().map(|v| v * 3.0).collect::<Vec<_>>(),
            cells,
            0.25,
        );
        assert_eq!(same.map(|t| t.cost), Some(0.0));
        // A unit mass against a 3-4-5 diagonal: 5 cells of 0.1 m.
        let mut a = vec![0.0f32; 64];
        let mut b = vec![0.0f32; 64];
        a[0] = 1.0;
        b[4 * cells + 3] = 2.0;
        let t = grid_emd(&a, &b, cells, 0.1).ok_or("no mass")?;
        assert!((t.cost - 0.5).abs() < 1e-12, "{t:?}");
        assert!(grid_emd(&a, &[0.0; 64], cells, 0.1).is_none());
        Ok(())
    }

    /// Dense 32 x 32 histograms (a softmax-like prediction against a path): optimal, and
    /// no cheaper than a feasible plan's lower bound (the distance between the means).
    #[test]
    fn dense_grid_histograms_solve_to_optimality() -> Result<(), String> {
        let cells = 32;
        let mut seed = 11;
        let pred: Vec<f32> = (0..cells * cells)
            .map(|k| {
                let (r, c) = ((k / cells) as f64, (k % cells) as f64);
                ((-((r - 12.0).powi(2) + (c - 20.0).powi(2)) / 40.0).exp() + 1e-4 * lcg(&mut seed))
                    as f32
            })
            .collect();
        let mut path = vec![0.0f32; cells * cells];
        for k in 0..20 {
            path[(16 + k / 4) * cells + 4 + k] = 1.0;
        }
        let t = grid_emd(&path, &pred, cells, 0.147).ok_or("no mass")?;
        assert!(t.optimal, "{t:?}");
        let mean = |h: &[f32]| {
            let s: f64 = h.iter().map(|v| f64::from(*v)).sum();
            h.iter().enumerate().fold(DVec2::ZERO, |acc, (k, v)| {
                acc + DVec2::new((k % cells) as f64 + 0.5, (k / cells) as f64 + 0.5)
                    * 0.147
                    * (f64::from(*v) / s)
            })
        };
        assert!(
            t.cost + 1e-9 >= (mean(&path) - mean(&pred)).length(),
            "{t:?}"
        );
        Ok(())
    }
}
