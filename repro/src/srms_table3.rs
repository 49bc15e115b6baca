//! Table III's closed-loop roots root by root: each of the paper's roots (mu = 1, 0.99, 0) beside
//! the nearest of ours, with the relative difference `|ours - paper| / |paper|`, and the checks
//! that tell a misprinted root from a model difference.
//!
//! The checks: a root that is ours times a power of ten (a digit dropped or added), and the
//! trace of the closed loop's state matrix, which fixes the sum of all its roots from the mass
//! matrix and the gains alone (`sum lambda = -tr(M^-1 (D + J^T K_d G))`): the paper's column
//! must sum to it as well, since the model's mass matrix reproduces all twelve open-loop
//! frequencies of Table III to 0.13 %. Likewise the product of the roots is
//! `det A = det(M^-1 (K + J^T K_p G))`: a root misprinted by a factor shows in `ln |det A|`.

use std::fmt;

use nalgebra::Complex;
use serde::Serialize;

use crate::error::ReproError;
use crate::srms::{closed_loop_matrix, PAPER_TABLE3_CLOSED};

/// The relative difference within which a root counts as reproduced.
pub const TOLERANCE: f64 = 0.01;

/// One root of Table III beside ours.
#[derive(Clone, Debug, Serialize)]
pub struct RootPair {
    /// The paper's root as printed (upper half-plane of a pair, or one of two real roots).
    pub paper: (f64, f64),
    pub ours: (f64, f64),
    /// `|ours - paper| / |paper|`.
    pub rel_diff: f64,
    /// `|ours| / |paper|` when it is within 1 % of a power of ten other than 1 (a dropped or
    /// added digit), else None.
    pub power_of_ten: Option<i32>,
}

/// One mu column.
#[derive(Clone, Debug, Serialize)]
pub struct RootColumn {
    pub mu: f64,
    /// In the paper's row order.
    pub roots: Vec<RootPair>,
    /// The sum of all 36 roots: ours (the trace), the paper's as printed, and the paper's with
    /// the roots flagged `power_of_ten` scaled back.
    pub trace: f64,
    pub paper_sum: f64,
    pub paper_sum_corrected: f64,
    /// `ln |det A|`, the sum of `ln |lambda|` over the 36 roots (`det A = det(M^-1 (K + J^T K_p
    /// G))`: the stiffness and the gains alone): ours, and the paper's with the flagged roots
    /// scaled back.
    pub ln_det: f64,
    pub paper_ln_det_corrected: f64,
    /// The paper's `sum ln |root|` as printed. `det A` does not depend on mu (the feedback's
    /// stiffness `J^T K_p [J_theta, mu J_e]` is block-triangular against `K = diag(0, K_ee)`), so
    /// the three printed columns must agree on it by themselves.
    pub paper_ln_det: f64,
}

/// Table III's closed-loop columns beside ours.
#[derive(Clone, Debug, Serialize)]
pub struct Table3Report {
    pub columns: Vec<RootColumn>,
}

/// The roots a printed cell stands for: "a ± jb" one upper root of a pair, "a, b" two real
/// roots (None if the text is not one of these).
pub fn parse_cell(cell: &str) -> Option<Vec<(f64, f64)>> {
    let num = |t: &str| t.trim().trim_end_matches('.').parse::<f64>().ok();
    if let Some((re, im)) = cell.split_once('±') {
        let im = im.trim().strip_prefix('j')?;
        return Some(vec![(num(re)?, num(im)?)]);
    }
    let (a, b) = cell.split_once(',')?;
    Some(vec![(num(a)?, 0.0), (num(b)?, 0.0)])
}

fn power_of_ten(ours: (f64, f64), paper: (f64, f64)) -> Option<i32> {
    let ratio = ours.0.hypot(ours.1) / paper.0.hypot(paper.1);
    let k = ratio.log10().round() as i32;
    let same_phase = (ours.1.atan2(ours.0) - paper.1.atan2(paper.0)).abs() < 0.01;
    (k != 0 && same_phase && (ratio / 10f64.powi(k) - 1.0).abs() < 0.01).then_some(k)
}

/// Matches every printed root of the mu column `col` (0, 1, 2 for mu = 1, 0.99, 0) with one of
/// ours, nearest relative difference first (each of ours used once).
fn column(col: usize, mu: f64) -> Result<RootColumn, ReproError> {
    let (a, _, _, _) = closed_loop_matrix(mu)?;
    let trace = a.trace();
    let ev = crate::srms::balance(&a).complex_eigenvalues();
    let ours: Vec<Complex<f64>> = ev
        .iter()
        .filter(|c| c.im >= -1e-9 * c.norm().max(1.0))
        .map(|c| Complex::new(c.re, c.im.abs()))
        .collect();
    let paper: Vec<(f64, f64)> = PAPER_TABLE3_CLOSED
        .iter()
        .map(|r| {
            parse_cell(r[col]).ok_or(ReproError::Singular {
                what: "a Table III cell that does not parse",
            })
        })
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .flatten()
        .collect();
    // Every (paper, ours) pair by relative difference; greedily the nearest unused, then
    // pairwise exchanges while they lower the total scale-free distance (log of the moduli'
    // ratio plus the phase difference), so that a root printed a digit short is still matched
    // to the root it stands for rather than to whichever is left.
    let mut pairs = Vec::new();
    for (i, p) in paper.iter().enumerate() {
        let pc = Complex::new(p.0, p.1);
        for (j, o) in ours.iter().enumerate() {
            pairs.push(((o - pc).norm() / pc.norm(), i, j));
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let (mut of_paper, mut used) = (vec![usize::MAX; paper.len()], vec![false; ours.len()]);
    for (_, i, j) in pairs {
        if of_paper[i] == usize::MAX && !used[j] {
            of_paper[i] = j;
            used[j] = true;
        }
    }
    let cost = |i: usize, j: usize| {
        let (p, o) = (Complex::new(paper[i].0, paper[i].1), ours[j]);
        (o.norm() / p.norm()).ln().abs() + (o.arg() - p.arg()).abs()
    };
    let mut improved = true;
    while improved {
        improved = false;
        for a in 0..paper.len() {
            for b in a + 1..paper.len() {
                let (ja, jb) = (of_paper[a], of_paper[b]);
                if ja == usize::MAX || jb == usize::MAX {
                    continue;
                }
                if cost(a, jb) + cost(b, ja) < cost(a, ja) + cost(b, jb) - 1e-12 {
                    of_paper.swap(a, b);
                    improved = true;
                }
            }
        }
    }
    let of_paper: Vec<Option<(usize, f64)>> = of_paper
        .iter()
        .enumerate()
        .map(|(i, &j)| {
            (j != usize::MAX).then(|| {
                let pc = Complex::new(paper[i].0, paper[i].1);
                (j, (ours[j] - pc).norm() / pc.norm())
            })
        })
        .collect();
    let mut roots = Vec::new();
    for (i, p) in paper.iter().enumerate() {
        let Some((j, d)) = of_paper[i] else { continue };
        let o = (ours[j].re, ours[j].im);
        roots.push(RootPair {
            paper: *p,
            ours: o,
            rel_diff: d,
            power_of_ten: power_of_ten(o, *p),
        });
    }
    // A pair's conjugate counts twice in the sum.
    let weight = |r: &(f64, f64)| if r.1 > 0.0 { 2.0 } else { 1.0 };
    let paper_sum = paper.iter().map(|p| weight(p) * p.0).sum();
    let paper_sum_corrected = roots
        .iter()
        .map(|r| weight(&r.paper) * r.paper.0 * r.power_of_ten.map_or(1.0, |k| 10f64.powi(k)))
        .sum();
    // ln |det A| = sum of ln |lambda| (a pair counts twice): ours, and the paper's with the
    // power-of-ten roots scaled back.
    let ln_abs = |r: &(f64, f64)| r.0.hypot(r.1).ln();
    let ln_det = roots
        .iter()
        .map(|r| weight(&r.ours) * ln_abs(&r.ours))
        .sum();
    let paper_ln_det_corrected = roots
        .iter()
        .map(|r| {
            weight(&r.paper)
                * (ln_abs(&r.paper) + r.power_of_ten.map_or(0.0, |k| k as f64 * 10f64.ln()))
        })
        .sum();
    let paper_ln_det = paper.iter().map(|p| weight(p) * ln_abs(p)).sum();
    Ok(RootColumn {
        mu,
        roots,
        trace,
        paper_sum,
        paper_sum_corrected,
        paper_ln_det,
        ln_det,
        paper_ln_det_corrected,
    })
}

/// The three columns of Table III's closed loop beside ours.
pub fn table3_closed_loop() -> Result<Table3Report, ReproError> {
    let columns = [1.0, 0.99, 0.0]
        .iter()
        .enumerate()
        .map(|(c, &mu)| column(c, mu))
        .collect::<Result<_, _>>()?;
    Ok(Table3Report { columns })
}

fn root(r: (f64, f64)) -> String {
    if r.1 > 0.0 {
        format!("{:.4} ± j{:.4}", r.0, r.1)
    } else {
        format!("{:.4}", r.0)
    }
}

impl fmt::Display for Table3Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Table III closed loop, root by root (theta_n = 0.4, v_d = 0): the paper's as printed, ours nearest, |ours - paper| / |paper|"
        )?;
        for c in &self.columns {
            let within = c.roots.iter().filter(|r| r.rel_diff <= TOLERANCE).count();
            writeln!(
                f,
                "mu = {}: {within} of {} roots within {} %",
                c.mu,
                c.roots.len(),
                TOLERANCE * 100.0
            )?;
            for r in &c.roots {
                let flag = match r.power_of_ten {
                    Some(k) => format!("  ours = paper x 10^{k}: a digit lost in print"),
                    None if r.rel_diff > TOLERANCE => "  outside".to_string(),
                    None => String::new(),
                };
                writeln!(
                    f,
                    "  paper {:>22}   ours {:>28}   {:>9.3} %{flag}",
                    root(r.paper),
                    root(r.ours),
                    r.rel_diff * 100.0
                )?;
            }
            writeln!(
                f,
                "  sum of the 36 roots: ours (trace of the state matrix) {:.6e}, the paper's as printed {:.6e}, with the flagged roots scaled back {:.6e}",
                c.trace, c.paper_sum, c.paper_sum_corrected
            )?;
            writeln!(
                f,
                "  ln |det A| = sum of ln |root| (the same for every mu): ours {:.4}, the paper's as printed {:.4}, with the flagged roots scaled back {:.4}, difference {:+.4}",
                c.ln_det,
                c.paper_ln_det,
                c.paper_ln_det_corrected,
                c.paper_ln_det_corrected - c.ln_det
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_parse_into_their_roots() {
        assert_eq!(parse_cell("-1.78 ± j0.60"), Some(vec![(-1.78, 0.60)]));
        assert_eq!(parse_cell("-167. ± j148."), Some(vec![(-167.0, 148.0)]));
        assert_eq!(
            parse_cell("-1.43, -3203"),
            Some(vec![(-1.43, 0.0), (-3203.0, 0.0)])
        );
        assert_eq!(parse_cell("nonsense"), None);
        assert_eq!(power_of_ten((-338720.0, 0.0), (-33800.0, 0.0)), Some(1));
        assert_eq!(power_of_ten((-3206.0, 0.0), (-3203.0, 0.0)), None);
    }

    /// Each column has the loop's 36 roots (18 printed cells of two), and the sum of our roots
    /// is the trace of the state matrix (the identity the misprint check rests on).
    #[test]
    fn every_printed_root_has_one_of_ours_and_the_sums_are_traces() {
        let r = table3_closed_loop().unwrap();
        for c in &r.columns {
            let weight = |x: &(f64, f64)| if x.1 > 0.0 { 2 } else { 1 };
            let n: i32 = c.roots.iter().map(|x| weight(&x.paper)).sum();
            assert_eq!(n, 36, "mu {}", c.mu);
            let ours: f64 = c
                .roots
                .iter()
                .map(|x| weight(&x.ours) as f64 * x.ours.0)
                .sum();
            // The greedy matching may leave a conjugate pair against two real printed roots;
            // where it does not, our matched roots sum to the trace.
            if c.roots
                .iter()
                .all(|x| (x.ours.1 > 0.0) == (x.paper.1 > 0.0))
            {
                assert!((ours - c.trace).abs() < 1e-6 * c.trace.abs(), "mu {}", c.mu);
            }
            // det A is independent of mu.
            // (To the eigenvalues' rounding: the fast roots reach 4e6 rad/s.)
            assert!((c.ln_det - r.columns[0].ln_det).abs() < 1e-3, "mu {}", c.mu);
            // mu = 0.99, the paper's choice: every root within 1 %.
            if c.mu == 0.99 {
                assert!(c.roots.iter().all(|x| x.rel_diff < TOLERANCE), "{c:?}");
            }
        }
    }
}
