"""The error figures of ``illum sweep`` (src/metrics.rs), for Mitsuba's curve.

Only numpy: ``python3 tests/mitsuba/error_metrics.py`` checks both figures
against the hand-computed example of src/metrics.rs's unit test.
"""

import numpy as np

# relMSE's epsilon: (x - ref)^2 / (ref^2 + EPSILON) (metrics::RELMSE_EPSILON).
EPSILON = 0.01


def rmse(image, reference):
    """sqrt(mean((x - ref)^2)) over all pixels and channels."""
    d = np.asarray(image, dtype=np.float64) - np.asarray(reference, dtype=np.float64)
    return float(np.sqrt(np.mean(d * d)))


def dropped_pixels(n):
    """ceil(0.0001 * n) in whole numbers, never all pixels (metrics::robust_dropped_pixels)."""
    return min(-(-n // 10000), max(n - 1, 0))


def robust_relmse(image, reference):
    """relMSE with the largest 0.01 % of per-pixel errors left out (metrics::robust_relmse).

    Per pixel, the mean over its three channels of (x - ref)^2 / (ref^2 + 0.01);
    the largest ceil(0.0001 * N) of the N pixels dropped; the mean of the rest.
    """
    x = np.asarray(image, dtype=np.float64)[..., :3].reshape(-1, 3)
    r = np.asarray(reference, dtype=np.float64)[..., :3].reshape(-1, 3)
    per_pixel = np.sort(np.mean((x - r) ** 2 / (r * r + EPSILON), axis=1))
    kept = len(per_pixel) - dropped_pixels(len(per_pixel))
    return float(np.mean(per_pixel[:kept])) if kept > 0 else 0.0


def _self_test():
    # src/metrics.rs, the_robust_relmse_drops_the_largest_pixel_errors_by_hand:
    # float32 images as illum's EXRs hold them.
    reference = np.full((2, 2, 3), 0.1, dtype=np.float32)
    image = reference.copy()
    image[0, 0] = [0.2, 0.1, 0.1]
    image[0, 1] = [0.3, 0.3, 0.3]
    image[1, 1] = [10.1, 10.1, 10.1]
    robust = robust_relmse(image, reference)
    assert abs(robust - 13 / 18) < 1e-6, robust
    assert [dropped_pixels(n) for n in (0, 1, 4, 10000, 10001, 320 * 180)] == [0, 0, 1, 1, 2, 6]
    assert abs(robust_relmse(np.full((1, 1, 3), 0.2), np.full((1, 1, 3), 0.1)) - 0.5) < 1e-6
    assert abs(rmse(np.array([[[1.0, 0.0, 0.5]]]), np.array([[[0.0, 0.0, 0.5]]])) - (1 / 3) ** 0.5) < 1e-12
    print(f'error_metrics: robust relMSE {robust:.9f} (13/18 = {13 / 18:.9f}); ok')


if __name__ == '__main__':
    _self_test()
