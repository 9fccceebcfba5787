//! Exact earth mover's distance (1-Wasserstein with Euclidean ground distance) between two
//! uniform point clouds, by min-cost flow (successive shortest paths with potentials).
//!
//! Point `i` of the first cloud carries `m` units and point `j` of the second `n` units
//! (for clouds of `n` and `m` points), so both total `n m` and all flows are integers: the
//! transport plan is exact, not approximated.

use crate::math::DVec2;
use crate::path;

/// EMD between uniform measures on `a` and `b`, metres. Zero when either is empty.
pub fn earth_movers_distance(a: &[DVec2], b: &[DVec2]) -> f64 {
    let (na, nb) = (a.len(), b.len());
    if na == 0 || nb == 0 {
        return 0.0;
    }
    if na == 1 {
        return b.iter().map(|q| (*q - a[0]).length()).sum::<f64>() / nb as f64;
    }
    if nb == 1 {
        return a.iter().map(|p| (*p - b[0]).length()).sum::<f64>() / na as f64;
    }
    let cost = |i: usize, j: usize| (a[i] - b[j]).length();
    let mut supply = vec![nb as u64; na];
    let mut demand = vec![na as u64; nb];
    // flow[i * nb + j]: units sent from a_i to b_j.
    let mut flow = vec![0u64; na * nb];
    // Node potentials: a nodes 0..na, b nodes na..na+nb.
    let mut pot = vec![0.0f64; na + nb];
    for j in 0..nb {
        pot[na + j] = (0..na).map(|i| cost(i, j)).fold(f64::INFINITY, f64::min);
    }
    let v = na + nb;
    let mut dist = vec![f64::INFINITY; v];
    let mut prev = vec![usize::MAX; v];
    let mut done = vec![false; v];
    let mut remaining: u64 = (na as u64) * (nb as u64);
    while remaining > 0 {
        dist.fill(f64::INFINITY);
        prev.fill(usize::MAX);
        done.fill(false);
        for i in 0..na {
            if supply[i] > 0 {
                dist[i] = 0.0;
            }
        }
        // Dense Dijkstra on reduced costs.
        loop {
            let mut u = usize::MAX;
            let mut best = f64::INFINITY;
            for (k, d) in dist.iter().enumerate() {
                if !done[k] && *d < best {
                    best = *d;
                    u = k;
                }
            }
            if u == usize::MAX {
                break;
            }
            done[u] = true;
            if u < na {
                for j in 0..nb {
                    let w = na + j;
                    if done[w] {
                        continue;
                    }
                    let rc = (cost(u, j) + pot[u] - pot[w]).max(0.0);
                    if best + rc < dist[w] {
                        dist[w] = best + rc;
                        prev[w] = u;
                    }
                }
            } else {
                let j = u - na;
                for i in 0..na {
                    if done[i] || flow[i * nb + j] == 0 {
                        continue;
                    }
                    let rc = (-cost(i, j) + pot[u] - pot[i]).max(0.0);
                    if best + rc < dist[i] {
                        dist[i] = best + rc;
                        prev[i] = u;
                    }
                }
            }
        }
        // The cheapest reachable sink with unmet demand.
        let mut sink = usize::MAX;
        let mut best = f64::INFINITY;
        for j in 0..nb {
            if demand[j] > 0 && dist[na + j] < best {
                best = dist[na + j];
                sink = na + j;
            }
        }
        if sink == usize::MAX {
            break;
        }
        let dmax = dist
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .fold(0.0, f64::max);
        for k in 0..v {
            pot[k] += if dist[k].is_finite() { dist[k] } else { dmax };
        }
        // Bottleneck along the path back to a source.
        let mut amount = demand[sink - na];
        let mut node = sink;
        while prev[node] != usize::MAX {
            let p = prev[node];
            if p >= na {
                // Backward arc b_j -> a_i cancels flow a_i -> b_j.
                amount = amount.min(flow[node * nb + (p - na)]);
            }
            node = p;
        }
        amount = amount.min(supply[node]);
        let source = node;
        let mut node = sink;
        while prev[node] != usize::MAX {
            let p = prev[node];
            if p < na {
                flow[p * nb + (node - na)] += amount;
            } else {
                flow[node * nb + (p - na)] -= amount;
            }
            node = p;
        }
        supply[source] -= amount;
        demand[sink - na] -= amount;
        remaining -= amount;
    }
    let mut total = 0.0;
    for i in 0..na {
        for j in 0..nb {
            let f = flow[i * nb + j];
            if f > 0 {
                total += f as f64 * cost(i, j);
            }
        }
    }
    total / ((na as f64) * (nb as f64))
}

/// drif's path EMD: both paths resampled at uniform spacing `step`, uniform mass per point.
pub fn path_emd(path_a: &[DVec2], path_b: &[DVec2], step: f64) -> f64 {
    earth_movers_distance(&path::resample(path_a, step), &path::resample(path_b, step))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(x0: f64, x1: f64, y: f64) -> Vec<DVec2> {
        vec![DVec2::new(x0, y), DVec2::new(x1, y)]
    }

    #[test]
    fn identical_paths_have_zero_emd() {
        let p = vec![DVec2::ZERO, DVec2::new(1.0, 0.5), DVec2::new(2.0, -0.3)];
        assert!(path_emd(&p, &p, 0.05) < 1e-12);
    }

    #[test]
    fn shifted_paths_are_the_shift_apart() {
        let a = vec![DVec2::ZERO, DVec2::new(1.0, 0.0), DVec2::new(1.0, 1.0)];
        let shift = DVec2::new(0.3, -0.4);
        let b: Vec<DVec2> = a.iter().map(|p| *p + shift).collect();
        let e = path_emd(&a, &b, 0.05);
        assert!((e - 0.5).abs() < 1e-9, "{e}");
    }

    #[test]
    fn unequal_lengths_match_the_one_dimensional_closed_form() {
        // Uniform on [0, 1] vs uniform on [0, 2]: W1 = integral |t - 2t| dt = 0.5. With
        // n + 1 and 2n + 1 equally spaced points the discrete value is 0.5 n / (n + 1) ... close.
        let e = path_emd(&line(0.0, 1.0, 0.0), &line(0.0, 2.0, 0.0), 0.01);
        assert!((e - 0.5).abs() < 0.01, "{e}");
        // Exactly by hand: {0, 1} vs {0, 1, 2} with masses 3 each vs 2 each: move 1 unit from 0
        // to 1 (cost 1) and 2 units from 1 to 2 (cost 2): total 3 / 6 = 0.5.
        let e = earth_movers_distance(
            &[DVec2::ZERO, DVec2::X],
            &[DVec2::ZERO, DVec2::X, DVec2::new(2.0, 0.0)],
        );
        assert!((e - 0.5).abs() < 1e-12, "{e}");
    }

    #[test]
    fn matches_brute_force_assignment_for_equal_sizes() {
        // With equal sizes the optimum is a permutation: check against all 5! of them.
        let a = [
            DVec2::new(0.0, 0.0),
            DVec2::new(1.0, 2.0),
            DVec2::new(3.0, 1.0),
            DVec2::new(-1.0, 0.5),
            DVec2::new(2.0, -2.0),
        ];
        let b = [
            DVec2::new(0.5, 1.0),
            DVec2::new(2.5, 2.0),
            DVec2::new(-1.0, -1.0),
            DVec2::new(1.0, -1.5),
            DVec2::new(0.0, 3.0),
        ];
        let mut best = f64::INFINITY;
        let mut perm = [0usize, 1, 2, 3, 4];
        permute(&mut perm, 0, &mut |p| {
            let c: f64 = (0..5).map(|i| (a[i] - b[p[i]]).length()).sum::<f64>() / 5.0;
            best = best.min(c);
        });
        let e = earth_movers_distance(&a, &b);
        assert!((e - best).abs() < 1e-12, "{e} vs {best}");
    }

    fn permute(p: &mut [usize; 5], k: usize, f: &mut impl FnMut(&[usize; 5])) {
        if k == p.len() {
            f(p);
            return;
        }
        for i in k..p.len() {
            p.swap(k, i);
            permute(p, k + 1, f);
            p.swap(k, i);
        }
    }
}
