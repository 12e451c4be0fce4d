//! Episode metrics with standard errors and a one-sided 95 % upper confidence bound on the
//! collision rate (Clopper–Pearson, exact).

use serde::{Deserialize, Serialize};

use crate::scene::Outcome;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeResult {
    pub episode: u64,
    pub outcome: Outcome,
    pub steps: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub episodes: u64,
    /// Mean steps of the episodes that reached the goal (NaN-free: 0 when none did).
    pub steps_mean: f64,
    pub steps_se: f64,
    /// Mean steps over all episodes, timeouts counted at the step limit (the original's metric).
    pub steps_all_mean: f64,
    pub steps_all_se: f64,
    pub goal_rate: f64,
    pub collision_rate: f64,
    pub collision_se: f64,
    pub collision_upper95: f64,
    pub timeout_rate: f64,
}

fn mean_se(xs: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = xs.clone().count() as f64;
    if n == 0.0 {
        return (0.0, 0.0);
    }
    let mean = xs.clone().sum::<f64>() / n;
    if n < 2.0 {
        return (mean, 0.0);
    }
    let var = xs.map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// Summarises results given in episode order (the order fixes the floating-point sums).
pub fn summarize(results: &[EpisodeResult]) -> Summary {
    let n = results.len() as u64;
    let nf = n.max(1) as f64;
    let goals = results.iter().filter(|r| r.outcome == Outcome::Goal);
    let (steps_mean, steps_se) = mean_se(goals.map(|r| f64::from(r.steps)));
    let (steps_all_mean, steps_all_se) = mean_se(results.iter().map(|r| f64::from(r.steps)));
    let count = |o: Outcome| results.iter().filter(|r| r.outcome == o).count() as u64;
    let collisions = count(Outcome::Collision);
    let p = collisions as f64 / nf;
    Summary {
        episodes: n,
        steps_mean,
        steps_se,
        steps_all_mean,
        steps_all_se,
        goal_rate: count(Outcome::Goal) as f64 / nf,
        collision_rate: p,
        collision_se: (p * (1.0 - p) / nf).sqrt(),
        collision_upper95: clopper_pearson_upper(collisions, n, 0.05),
        timeout_rate: count(Outcome::Timeout) as f64 / nf,
    }
}

fn ln_gamma(x: f64) -> f64 {
    // Lanczos approximation (g = 7, n = 9), accurate to ~1e-15 for x > 0.
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + 7.5;
    let mut a = C[0];
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// P(X <= k) for X ~ Binomial(n, p).
pub fn binomial_cdf(k: u64, n: u64, p: f64) -> f64 {
    if k >= n || p <= 0.0 {
        return 1.0;
    }
    if p >= 1.0 {
        return 0.0;
    }
    let (nf, lp, lq) = (n as f64, p.ln(), (1.0 - p).ln());
    let ln_n = ln_gamma(nf + 1.0);
    let mut total = 0.0;
    for i in 0..=k {
        let fi = i as f64;
        total +=
            (ln_n - ln_gamma(fi + 1.0) - ln_gamma(nf - fi + 1.0) + fi * lp + (nf - fi) * lq).exp();
    }
    total.min(1.0)
}

/// One-sided upper confidence bound at level 1 - alpha for a binomial proportion with `k`
/// successes out of `n` (exact: the p with P(X <= k | p) = alpha).
pub fn clopper_pearson_upper(k: u64, n: u64, alpha: f64) -> f64 {
    if n == 0 || k >= n {
        return 1.0;
    }
    let (mut lo, mut hi) = (k as f64 / n as f64, 1.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if binomial_cdf(k, n, mid) > alpha {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_collisions_gives_rule_of_three() {
        // With no event in n trials the exact bound is 1 - alpha^(1/n), about 3/n.
        let ub = clopper_pearson_upper(0, 10_000, 0.05);
        assert!(
            (ub - (1.0 - 0.05f64.powf(1.0 / 10_000.0))).abs() < 1e-9,
            "{ub}"
        );
    }

    #[test]
    fn upper_bound_brackets_the_estimate() {
        let ub = clopper_pearson_upper(50, 1000, 0.05);
        // Reference value (R: binom.test(50, 1000, alternative = "less")$conf.int[2]) = 0.06250.
        assert!((ub - 0.0625).abs() < 5e-4, "{ub}");
    }

    #[test]
    fn binomial_cdf_small_case() {
        // n = 3, p = 0.5: P(X <= 1) = 4/8.
        assert!((binomial_cdf(1, 3, 0.5) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn summary_counts_outcomes() {
        let r = |episode, outcome, steps| EpisodeResult {
            episode,
            outcome,
            steps,
        };
        let s = summarize(&[
            r(0, Outcome::Goal, 100),
            r(1, Outcome::Goal, 120),
            r(2, Outcome::Collision, 30),
            r(3, Outcome::Timeout, 400),
        ]);
        assert_eq!(s.episodes, 4);
        assert!((s.steps_mean - 110.0).abs() < 1e-12);
        assert!((s.steps_se - 10.0).abs() < 1e-12);
        assert!((s.goal_rate - 0.5).abs() < 1e-12);
        assert!((s.collision_rate - 0.25).abs() < 1e-12);
        assert!((s.timeout_rate - 0.25).abs() < 1e-12);
        assert!((s.steps_all_mean - 162.5).abs() < 1e-12);
    }
}
