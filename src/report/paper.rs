//! The values the paper states in its figures, copied from its LaTeX source (the pgfplots
//! tables of Fig. 6 `fig:comptime` and Fig. 7 `fig:barplots`): Bouton et al., IV 2019. They are
//! the reference marks of the report, never our results.
//!
//! Fig. 7's steps count every episode, timeouts at 400 steps (the original evaluation's
//! `n_steps(hist)`), which is our `steps_all_mean`; its collisions are rates over 10,000
//! episodes. Its "updater" is the ensemble of RNNs (our `ensemble`); "no updater" is the
//! latest observation (our `previous`).

/// One of the paper's Fig. 7 series: a policy on a belief, per scenario a–e.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperSeries {
    /// The paper's legend entry.
    pub label: &'static str,
    /// Our policy name.
    pub policy: &'static str,
    /// Our updater name for the paper's belief.
    pub updater: &'static str,
    /// (mean, standard error) of the steps over all episodes, scenarios a–e.
    pub steps: [(f64, f64); 5],
    /// (rate, standard error) of collisions, scenarios a–e.
    pub collisions: [(f64, f64); 5],
}

/// The scenarios of Fig. 7, in the order of the arrays.
pub const SCENARIOS: [&str; 5] = ["a", "b", "c", "d", "e"];

/// Fig. 7, every series the paper plots.
pub const FIG7: [PaperSeries; 5] = [
    PaperSeries {
        label: "RL updater",
        policy: "rl",
        updater: "ensemble",
        steps: [
            (97.191, 0.4952374299),
            (163.405, 0.8185292221952664),
            (92.689, 0.4421718488),
            (122.59, 0.4596525540780454),
            (136.627, 0.9419082643),
        ],
        collisions: [
            (0.018, 0.00133017644),
            (0.041, 0.0019838941090279585),
            (0.045, 0.00207407854),
            (0.002, 0.0004469897088298563),
            (0.003, 0.00054717401),
        ],
    },
    PaperSeries {
        label: "Rule-based no updater",
        policy: "rule-based",
        updater: "previous",
        steps: [
            (115.589, 0.4710533932),
            (109.622, 0.5507169879),
            (125.609, 0.5260076958),
            (103.58, 0.1941603931),
            (365.301, 0.8106228156),
        ],
        collisions: [
            (0.008, 0.0008912880500000001),
            (0.015, 0.0012161328),
            (0.0, 0.0),
            (0.0, 0.0),
            (0.001, 0.00031622777),
        ],
    },
    PaperSeries {
        label: "Rule-based updater",
        policy: "rule-based",
        updater: "ensemble",
        steps: [
            // The paper's upper and lower errors of a differ (0.33301773382 and 0.3301773382,
            // a typo in one of them); the lower one is kept.
            (108.632, 0.3301773382),
            (122.906, 0.7497327628),
            (122.312, 0.4410185517),
            (100.379, 0.1984593712),
            (331.513, 0.9563173772),
        ],
        collisions: [
            (0.0, 0.0),
            (0.005, 0.0007056897299999999),
            (0.0, 0.0),
            (0.0, 0.0),
            (0.0, 0.0),
        ],
    },
    PaperSeries {
        label: "Safe-RL updater",
        policy: "safe-rl",
        updater: "ensemble",
        steps: [
            (124.945, 0.2679884612),
            (98.019, 0.2694384178),
            (122.376, 0.49652855209999996),
            (107.575, 0.21179966149999999),
            (172.778, 1.083850268),
        ],
        collisions: [(0.0, 0.0); 5],
    },
    PaperSeries {
        label: "Safe-Rule-based updater",
        policy: "safe-rule-based",
        updater: "ensemble",
        steps: [
            (105.649, 0.16985178690000002),
            (101.658, 0.14514672290882483),
            (129.632, 0.41289264699999995),
            (120.862, 0.2575815285),
            (258.411, 1.337956029),
        ],
        collisions: [(0.0, 0.0); 5],
    },
];

/// The paper's series for our (policy, updater), and whether the belief is the same: the
/// exact series when the paper ran that pair; otherwise the paper's series of the same policy
/// on its ensemble updater (the only belief it ran the other policies on). `None` for a
/// policy the paper does not have.
pub fn fig7_series(policy: &str, updater: &str) -> Option<(&'static PaperSeries, bool)> {
    if let Some(s) = FIG7
        .iter()
        .find(|s| s.policy == policy && s.updater == updater)
    {
        return Some((s, true));
    }
    FIG7.iter()
        .find(|s| s.policy == policy && s.updater == "ensemble")
        .map(|s| (s, false))
}

/// The paper's value for a scenario: (steps, se), (collision rate, se).
pub fn fig7_value(s: &PaperSeries, scenario: &str) -> Option<((f64, f64), (f64, f64))> {
    let i = SCENARIOS.iter().position(|x| *x == scenario)?;
    Some((s.steps[i], s.collisions[i]))
}

/// Fig. 6: online computation time (ms) against the number of cars, one pedestrian.
pub struct PaperTiming {
    pub label: &'static str,
    /// (number of cars, milliseconds).
    pub ms: [(u32, f64); 10],
}

/// Fig. 6, "Safe RL Policy": one decision of the decomposed safe-RL policy (our `safe-rl`).
pub const FIG6_DECISION: PaperTiming = PaperTiming {
    label: "paper: Safe RL Policy",
    ms: [
        (1, 16.9812),
        (2, 32.0119),
        (3, 49.743),
        (4, 59.8401),
        (5, 73.7714),
        (6, 96.19),
        (7, 103.81),
        (8, 114.49),
        (9, 118.77),
        (10, 139.9),
    ],
};

/// Fig. 6, "Ensemble Belief Update": one update of the RNN ensemble (our `ensemble`).
pub const FIG6_UPDATE: PaperTiming = PaperTiming {
    label: "paper: Ensemble Belief Update",
    ms: [
        (1, 24.4736),
        (2, 27.8628),
        (3, 28.9514),
        (4, 35.4398),
        (5, 46.0694),
        (6, 55.98),
        (7, 65.9428),
        (8, 65.44),
        (9, 71.3),
        (10, 76.128),
    ],
};
