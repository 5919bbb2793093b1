//! The sweep's reference: the depth it is rendered at, and the rule that
//! its own noise must be well below the errors measured against it.
//!
//! Every error of the sweep is measured against the reference, so it holds
//! the reference's noise too (error² = bias² + noise² + reference noise²).
//! Where the reference's noise is as large as the errors, every curve comes
//! out at that noise, and a time-to-equal-error ratio between two of them
//! compares nothing. Hence the rule ([`check_reference`]): the reference's
//! noise, in RMSE, must be at most a third ([`NOISE_MARGIN`]) of the smallest
//! RMSE it is compared with (the sweep's renders' and Mitsuba's); otherwise
//! the sweep is refused, with both numbers and what to do. The noise is known
//! when the sweep rendered the reference (from its per-pixel variance) or
//! from the REF.json an earlier sweep wrote beside a given REF.exr; where it
//! is unknown, the sweep goes on and says that its figures are unverified.

use super::ReferenceInfo;
use serde::Serialize;

/// The smallest error must be at least this many times the reference's noise.
pub const NOISE_MARGIN: f64 = 3.0;

/// The max_depth of the reference the sweep renders: `explicit`
/// (`--reference-depth`) when given; else the deepest of the curves' depths
/// (`--max-depth`; −1, no limit, if any of them is −1); else the scene's
/// max_depth (the depth of the one global curve).
pub fn reference_depth(explicit: Option<i32>, curve_depths: &[i32], scene_depth: i32) -> i32 {
    explicit.unwrap_or_else(|| {
        curve_depths
            .iter()
            .copied()
            .max_by_key(|&d| if d < 0 { i32::MAX } else { d })
            .unwrap_or(scene_depth)
    })
}

/// "no depth limit" or "max_depth 8".
pub fn depth_words(depth: i32) -> String {
    if depth < 0 {
        "no depth limit".into()
    } else {
        format!("max_depth {depth}")
    }
}

/// What the sweep found of its reference's noise (`sweep.json`: `reference_check`).
#[derive(Clone, Debug, Serialize)]
pub struct ReferenceCheck {
    /// True: the reference's noise is known and at most a third of the
    /// smallest error. False: its noise is unknown, and so the errors and
    /// ratios are unverified (a sweep whose check fails is refused instead).
    pub verified: bool,
    /// The reference's own noise in RMSE, when known.
    pub noise_rmse: Option<f64>,
    /// The smallest RMSE measured against it.
    pub smallest_rmse: f64,
    /// Which render that is: "global, max_depth 8, 64 spp", "Mitsuba 3, 256 spp".
    pub smallest_at: String,
}

/// The spp at which a reference of `spp` samples and noise `noise` would
/// meet the rule against a render whose error, its own part and the
/// reference's noise together, is `smallest`. The render's own part is
/// e = √(smallest² − noise²); the reference's noise n′ = noise·√(spp/spp′)
/// must satisfy 3n′ ≤ √(e² + n′²), that is n′ ≤ e/√8, so
/// spp′ = spp · 8 · noise² / e². None where e is 0: every error measured is
/// within the reference's noise, and nothing says how far it must fall.
pub fn spp_needed(spp: u32, noise: f64, smallest: f64) -> Option<f64> {
    let own2 = smallest * smallest - noise * noise;
    let m2 = NOISE_MARGIN * NOISE_MARGIN - 1.0;
    (own2 > 0.0).then(|| (f64::from(spp) * m2 * noise * noise / own2).ceil())
}

/// The rule of this module: Ok when the reference's noise is at most
/// 1/[`NOISE_MARGIN`] of `smallest_rmse` (verified) or unknown (not
/// verified); Err with the message of the refusal otherwise.
pub fn check_reference(
    reference: &ReferenceInfo,
    smallest_rmse: f64,
    smallest_at: &str,
) -> Result<ReferenceCheck, String> {
    let check = ReferenceCheck {
        verified: reference.noise_rmse.is_some(),
        noise_rmse: reference.noise_rmse,
        smallest_rmse,
        smallest_at: smallest_at.to_string(),
    };
    let Some(noise) = reference.noise_rmse else {
        return Ok(check);
    };
    if NOISE_MARGIN * noise <= smallest_rmse {
        return Ok(check);
    }
    let advice = if reference.rendered {
        let spp = reference.spp.unwrap_or(1);
        let needed = match spp_needed(spp, noise, smallest_rmse) {
            Some(n) => format!("about {n:.0} would meet the rule here"),
            None => "but every error measured is within its noise, so it must fall by far more than a third".into(),
        };
        let depth = reference.max_depth.map(depth_words).unwrap_or_default();
        format!(
            "render a better one: more --reference-spp (it had {spp}; its noise falls as 1/√spp: {needed}), \
             a depth limit if its paths diverge (--reference-depth D, or max_depth in the scene; it was rendered with {depth}), \
             or pass --reference with a converged EXR"
        )
    } else {
        "pass a better --reference (rendered with more spp, or with a depth limit if its paths diverge), \
         or leave --reference out and let the sweep render one (--reference-spp N, --reference-depth D)"
            .to_string()
    };
    Err(format!(
        "sweep refused: the reference's own noise, RMSE {noise:.3e}, is more than a third of the smallest error it is to measure, \
         RMSE {smallest_rmse:.3e} ({smallest_at}); every error here would be mostly the reference's noise, and so would every ratio drawn from them. \
         To measure these errors, {advice}. Nothing but the reference was written."
    ))
}

/// The note of a sweep whose reference's noise is unknown.
pub fn unknown_noise_note(reference_path: &str, check: &ReferenceCheck) -> String {
    format!(
        "the reference's own noise is unknown ({reference_path} has no REF.json beside it that gives noise_rmse): \
         nothing tells it from the errors measured against it, so the errors and the time-to-equal-error ratios are unverified \
         (the rule: its noise must be at most a third of the smallest error, here RMSE {:.3e})",
        check.smallest_rmse
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rendered(spp: u32, noise: Option<f64>) -> ReferenceInfo {
        ReferenceInfo {
            path: "out/reference.exr".into(),
            rendered: true,
            spp: Some(spp),
            max_depth: Some(-1),
            seconds: Some(1.0),
            noise_rmse: noise,
        }
    }

    #[test]
    fn the_reference_is_rendered_at_the_deepest_curve_unless_told() {
        assert_eq!(reference_depth(None, &[3, 8], 5), 8);
        assert_eq!(reference_depth(None, &[3, -1, 8], 5), -1);
        assert_eq!(reference_depth(None, &[], 5), 5);
        assert_eq!(reference_depth(Some(-1), &[3, 8], 5), -1);
        assert_eq!(reference_depth(Some(2), &[3, 8], 5), 2);
    }

    #[test]
    fn a_reference_noisier_than_a_third_of_the_smallest_error_is_refused() {
        // 3 · 0.125 = 0.375 ≤ 0.375 (exact in binary): passes, at the boundary.
        let ok = check_reference(&rendered(256, Some(0.125)), 0.375, "local, 64 spp").unwrap();
        assert!(ok.verified);
        let e = check_reference(
            &rendered(256, Some(0.1)),
            0.2,
            "global, max_depth 8, 64 spp",
        )
        .unwrap_err();
        assert!(
            e.starts_with(
                "sweep refused: the reference's own noise, RMSE 1.000e-1, is more than a third of the smallest error it is to measure, RMSE 2.000e-1 (global, max_depth 8, 64 spp)"
            ),
            "{e}"
        );
        // The render's own error √(0.2² − 0.1²) = √0.03; 256 · 8 · 0.01 / 0.03 = 682.7.
        assert!(
            e.contains("it had 256; its noise falls as 1/√spp: about 683 would meet the rule here"),
            "{e}"
        );
        assert!(e.contains("it was rendered with no depth limit"), "{e}");
        let mut given = rendered(256, Some(0.1));
        given.rendered = false;
        let e = check_reference(&given, 0.2, "local, 4 spp").unwrap_err();
        assert!(e.contains("pass a better --reference"), "{e}");
        // Errors no larger than the noise: no count can be worked out.
        let e = check_reference(&rendered(2, Some(0.25)), 0.23, "global, 64 spp").unwrap_err();
        assert!(
            e.contains("every error measured is within its noise"),
            "{e}"
        );
    }

    #[test]
    fn the_spp_needed_brings_the_noise_to_a_third_of_the_new_error() {
        let (spp, noise, smallest) = (256, 0.0223, 0.0466);
        let n = spp_needed(spp, noise, smallest).unwrap();
        // At n spp the noise is noise·√(256/n); the error √(own² + that²).
        let own2 = smallest * smallest - noise * noise;
        let new_noise = noise * (f64::from(spp) / n).sqrt();
        assert!(3.0 * new_noise <= (own2 + new_noise * new_noise).sqrt());
        let fewer = noise * (f64::from(spp) / (n - 2.0)).sqrt();
        assert!(3.0 * fewer > (own2 + fewer * fewer).sqrt());
    }

    #[test]
    fn a_reference_of_unknown_noise_passes_unverified() {
        let c = check_reference(&rendered(256, None), 1e-9, "local, 1 spp").unwrap();
        assert!(!c.verified);
        assert!(unknown_noise_note("r.exr", &c).contains("unverified"));
    }
}
