//! "Model only what a scene needs": which renders of the sweep are worth
//! their time, and the least model that reaches a given error.
//!
//! Both are measured in the robust relMSE ([`crate::metrics::robust_relmse`]:
//! relMSE with ε = 0.01, the largest 0.01 % of per-pixel errors left out), so
//! that a few fireflies do not decide which model is enough.
//!
//! - The Pareto front ([`pareto_front`]): the renders, over all curves, that
//!   no other render beats on both time and error, sorted by time. For any
//!   error level, the first of them at or below it is the cheapest mode,
//!   max_depth, sampler and spp that reaches it.
//! - A target error ([`target`]): per curve, its cheapest render at or below
//!   the target (or that it never gets there, and how low it gets); the
//!   cheapest of all, the least model that reaches the target; and the time
//!   that takes against the full model (the deepest global curve).

use super::SweepPoint;
use serde::Serialize;

/// The name of the error the front and the target are measured in.
pub const FRONT_METRIC: &str = "robust_relmse";

/// The renders that no other render beats, on both time and robust relMSE:
/// a render is dropped when another one is at least as fast and at least as
/// close, and strictly one of the two; of two exactly equal, the first in
/// the sweep's order stays. Sorted by time, the front's errors fall.
pub fn pareto_front(points: &[SweepPoint]) -> Vec<SweepPoint> {
    let mut order: Vec<usize> = (0..points.len()).collect();
    // Stable: equal times and errors keep the sweep's order.
    order.sort_by(|&a, &b| {
        let (p, q) = (&points[a], &points[b]);
        p.seconds
            .total_cmp(&q.seconds)
            .then(p.robust_relmse.total_cmp(&q.robust_relmse))
    });
    let mut front = Vec::new();
    let mut lowest = f64::INFINITY;
    for i in order {
        if points[i].robust_relmse < lowest {
            lowest = points[i].robust_relmse;
            front.push(points[i].clone());
        }
    }
    front
}

/// One curve against the target.
#[derive(Clone, Debug, Serialize)]
pub struct TargetCurve {
    pub curve: String,
    /// Its fastest render at or below the target; None: it never gets there.
    pub reached: Option<SweepPoint>,
    /// Its lowest robust relMSE, and the spp of that render.
    pub lowest_robust_relmse: f64,
    pub lowest_at_spp: u32,
}

/// `--target-error E` (`sweep.json`: `target`).
#[derive(Clone, Debug, Serialize)]
pub struct TargetReport {
    /// "robust_relmse": the metric of `error`.
    pub metric: &'static str,
    pub error: f64,
    /// In the order of the report's curves.
    pub curves: Vec<TargetCurve>,
    /// The fastest render of all that reaches the target: the least model
    /// that does.
    pub cheapest: Option<SweepPoint>,
    /// The full model's fastest render that reaches the target: that of the
    /// deepest global curve (max_depth −1 deepest; of its samplers, the
    /// fastest). None when it has no render that gets there.
    pub full_model: Option<SweepPoint>,
    /// The full model's curve, reached or not (None: no global curve).
    pub full_model_curve: Option<String>,
    /// cheapest.seconds / full_model.seconds.
    pub time_against_full_model: Option<f64>,
    /// The same in one sentence, as the sweep prints it.
    pub summary: String,
}

/// The target report of `points` (any order) for the `curves` (labels, in
/// the report's order), where `full_model_curves` are the labels of the
/// deepest global curve's samplers.
pub fn target(
    points: &[SweepPoint],
    curves: &[String],
    full_model_curves: &[String],
    error: f64,
) -> TargetReport {
    let fastest = |a: &&SweepPoint, b: &&SweepPoint| a.seconds.total_cmp(&b.seconds);
    let per_curve: Vec<TargetCurve> = curves
        .iter()
        .filter_map(|label| {
            let own: Vec<&SweepPoint> = points.iter().filter(|p| &p.curve == label).collect();
            let lowest = own
                .iter()
                .min_by(|a, b| a.robust_relmse.total_cmp(&b.robust_relmse))?;
            Some(TargetCurve {
                curve: label.clone(),
                reached: own
                    .iter()
                    .filter(|p| p.robust_relmse <= error)
                    .min_by(|a, b| fastest(a, b))
                    .map(|p| (*p).clone()),
                lowest_robust_relmse: lowest.robust_relmse,
                lowest_at_spp: lowest.spp,
            })
        })
        .collect();
    let reached = || per_curve.iter().filter_map(|c| c.reached.as_ref());
    let cheapest = reached().min_by(fastest).cloned();
    let full_model = reached()
        .filter(|p| full_model_curves.contains(&p.curve))
        .min_by(fastest)
        .cloned();
    let full_model_curve = full_model
        .as_ref()
        .map(|p| p.curve.clone())
        .or_else(|| full_model_curves.first().cloned());
    let time_against_full_model = match (&cheapest, &full_model) {
        (Some(c), Some(f)) if f.seconds > 0.0 => Some(c.seconds / f.seconds),
        _ => None,
    };
    let summary = summary(
        error,
        &per_curve,
        cheapest.as_ref(),
        full_model.as_ref(),
        full_model_curve.as_deref(),
    );
    TargetReport {
        metric: FRONT_METRIC,
        error,
        curves: per_curve,
        cheapest,
        full_model,
        full_model_curve,
        time_against_full_model,
        summary,
    }
}

/// "robust relMSE ≤ 1.000e-2: local cannot reach it (lowest 3.1e-2, at
/// 256 spp); global, max_depth 3 reaches it at 64 spp in 0.400 s; …. The
/// least model that reaches it: global, max_depth 3, 64 spp, 0.400 s, 0.57×
/// the time of the full model (global, max_depth 8: 0.700 s)."
fn summary(
    error: f64,
    curves: &[TargetCurve],
    cheapest: Option<&SweepPoint>,
    full: Option<&SweepPoint>,
    full_curve: Option<&str>,
) -> String {
    let each: Vec<String> = curves
        .iter()
        .map(|c| match &c.reached {
            Some(p) => format!(
                "{} reaches it at {} spp in {:.3} s",
                c.curve, p.spp, p.seconds
            ),
            None => format!(
                "{} cannot reach it (lowest {:.3e}, at {} spp)",
                c.curve, c.lowest_robust_relmse, c.lowest_at_spp
            ),
        })
        .collect();
    let mut s = format!("robust relMSE ≤ {error:.3e}: {}.", each.join("; "));
    match (cheapest, full, full_curve) {
        (None, _, _) => s += " No render of the sweep reaches it.",
        (Some(c), Some(f), _) if c.curve == f.curve => {
            s += &format!(
                " The least model that reaches it is the full model: {}, {} spp, {:.3} s.",
                c.curve, c.spp, c.seconds
            )
        }
        (Some(c), Some(f), _) => {
            s += &format!(
                " The least model that reaches it: {}, {} spp, {:.3} s, {:.2}× the time of the full model ({}: {:.3} s).",
                c.curve,
                c.spp,
                c.seconds,
                c.seconds / f.seconds,
                f.curve,
                f.seconds
            )
        }
        (Some(c), None, Some(full)) => {
            s += &format!(
                " The least model that reaches it: {}, {} spp, {:.3} s; the full model ({full}) does not within the sweep.",
                c.curve, c.spp, c.seconds
            )
        }
        (Some(c), None, None) => {
            s += &format!(
                " The least model that reaches it: {}, {} spp, {:.3} s.",
                c.curve, c.spp, c.seconds
            )
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(curve: &str, spp: u32, seconds: f64, robust: f64) -> SweepPoint {
        SweepPoint {
            curve: curve.to_string(),
            mode: if curve == "local" { "local" } else { "global" },
            max_depth: None,
            sampler: "independent",
            spp,
            seconds,
            rays: 0,
            mrays_per_second: 0.0,
            samples_per_second: 0.0,
            rmse: robust.sqrt(),
            relmse: robust,
            robust_relmse: robust,
            flip: 0.0,
            noise_rmse: None,
        }
    }

    /// local flattens at 0.03; max_depth 3 at 0.004; max_depth 8 goes on falling.
    fn points() -> Vec<SweepPoint> {
        vec![
            point("local", 1, 0.1, 0.08),
            point("local", 4, 0.3, 0.035),
            point("local", 16, 1.2, 0.030),
            point("global, max_depth 3", 1, 0.2, 0.09),
            point("global, max_depth 3", 4, 0.5, 0.02),
            point("global, max_depth 3", 16, 1.9, 0.004),
            point("global, max_depth 8", 1, 0.3, 0.10),
            point("global, max_depth 8", 4, 0.9, 0.025),
            point("global, max_depth 8", 16, 3.0, 0.005),
            point("global, max_depth 8", 64, 12.0, 0.001),
            // Exactly as fast and as close as the render before: a tie, dropped.
            point("global, max_depth 8, sobol", 64, 12.0, 0.001),
        ]
    }

    #[test]
    fn the_pareto_front_drops_dominated_renders_and_is_sorted_by_time() {
        let front: Vec<(String, u32)> = pareto_front(&points())
            .into_iter()
            .map(|p| (p.curve, p.spp))
            .collect();
        let expected = [
            ("local", 1),                // 0.1 s, 0.08: the fastest
            ("local", 4), // 0.3 s, 0.035 (max_depth 8 at 1 spp, 0.3 s, 0.10: dropped)
            ("global, max_depth 3", 4), // 0.5 s, 0.02
            ("global, max_depth 3", 16), // 1.9 s, 0.004 (local 16: 1.2 s but 0.030 > 0.02, dropped)
            ("global, max_depth 8", 64), // 12 s, 0.001 (max_depth 8 at 16, 3 s, 0.005: dropped)
        ];
        let expected: Vec<(String, u32)> =
            expected.iter().map(|(c, n)| (c.to_string(), *n)).collect();
        assert_eq!(front, expected);
    }

    fn labels() -> Vec<String> {
        ["local", "global, max_depth 3", "global, max_depth 8"]
            .map(String::from)
            .to_vec()
    }

    #[test]
    fn a_target_names_the_cheapest_render_of_each_curve_and_of_all() {
        let full = vec!["global, max_depth 8".to_string()];
        let t = target(&points(), &labels(), &full, 0.01);
        assert!(t.curves[0].reached.is_none());
        assert_eq!(t.curves[0].lowest_robust_relmse, 0.030);
        let reached = |i: usize| t.curves[i].reached.as_ref().map(|p| p.spp);
        assert_eq!((reached(1), reached(2)), (Some(16), Some(16)));
        let cheapest = t.cheapest.as_ref().unwrap();
        assert_eq!(
            (cheapest.curve.as_str(), cheapest.spp),
            ("global, max_depth 3", 16)
        );
        assert_eq!(t.full_model.as_ref().unwrap().seconds, 3.0);
        assert!((t.time_against_full_model.unwrap() - 1.9 / 3.0).abs() < 1e-12);
        assert_eq!(
            t.summary,
            "robust relMSE ≤ 1.000e-2: local cannot reach it (lowest 3.000e-2, at 16 spp); \
             global, max_depth 3 reaches it at 16 spp in 1.900 s; \
             global, max_depth 8 reaches it at 16 spp in 3.000 s. \
             The least model that reaches it: global, max_depth 3, 16 spp, 1.900 s, 0.63× the time of the full model (global, max_depth 8: 3.000 s)."
        );
        // Below what max_depth 3 can reach, the full model is the least.
        let t = target(&points(), &labels(), &full, 0.002);
        assert!(t.summary.ends_with(
            "The least model that reaches it is the full model: global, max_depth 8, 64 spp, 12.000 s."
        ), "{}", t.summary);
        // Below everything.
        let t = target(&points(), &labels(), &full, 1e-4);
        assert!(t.cheapest.is_none() && t.full_model.is_none());
        assert!(
            t.summary.ends_with("No render of the sweep reaches it."),
            "{}",
            t.summary
        );
        // Local reaches a lax target first of all.
        let t = target(&points(), &labels(), &full, 0.05);
        let c = t.cheapest.unwrap();
        assert_eq!((c.curve.as_str(), c.spp), ("local", 4));
    }
}
