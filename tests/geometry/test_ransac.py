import math

import numpy as np
import pytest
import torch

from posenet.geometry import ransac
from posenet.geometry.procrustes import umeyama
from posenet.geometry.ransac import (
    RansacResult,
    _horn_rotations,
    _similarity_from_moments,
    ransac_umeyama,
)
from posenet.geometry.rotations import geodesic_distance, random_rotations

DTYPES = [torch.float32, torch.float64]


def _nocs_problem(batch, n, outlier_ratio, seed, dtype=torch.float32, noise=0.0):
    """NOCS-like correspondences: src in the unit cube centred at 0, dst in metres at ~1 m."""
    gen = torch.Generator().manual_seed(seed)
    R = random_rotations(batch, generator=gen, dtype=torch.float64)
    scale = 0.1 + 0.3 * torch.rand(batch, generator=gen, dtype=torch.float64)
    t = torch.randn(*batch, 3, generator=gen, dtype=torch.float64) * 0.1
    t[..., 2] += 1.0
    src = torch.rand(*batch, n, 3, generator=gen, dtype=torch.float64) - 0.5
    dst = scale[..., None, None] * src @ R.transpose(-1, -2) + t[..., None, :]
    dst = dst + noise * torch.randn(dst.shape, generator=gen, dtype=torch.float64)
    outliers = torch.rand(*batch, n, generator=gen) < outlier_ratio
    # Gross depth outliers: points anywhere in a 60 cm box around the object.
    wild = t[..., None, :] + 0.6 * (torch.rand(dst.shape, generator=gen, dtype=torch.float64) - 0.5)
    dst = torch.where(outliers[..., None], wild, dst)
    return src.to(dtype), dst.to(dtype), scale, R, t, outliers


def _degrees(R_a, R_b):
    return torch.rad2deg(geodesic_distance(R_a.double(), R_b.double()))


@pytest.mark.parametrize("dtype", DTYPES)
def test_recovers_pose_with_30_percent_gross_outliers_where_umeyama_does_not(dtype):
    src, dst, scale, R, t, outliers = _nocs_problem((16,), 1000, 0.3, seed=0, dtype=dtype)
    result = ransac_umeyama(src, dst, seed=1)
    assert isinstance(result, RansacResult)
    assert result.R.dtype == dtype and bool(result.success.all())
    assert float(_degrees(result.R, R).max()) < 0.5
    assert float(((result.scale.double() - scale) / scale).abs().max()) < 0.005
    assert float((result.t.double() - t).norm(dim=-1).max()) < 0.002
    # The inliers are the true inliers (a wild point may fall inside the threshold by chance).
    assert bool((result.inliers | outliers).all())
    assert float((result.inliers & outliers).sum()) < 0.05 * float(outliers.sum())
    s_plain, R_plain, _ = umeyama(src, dst)
    assert (
        float(_degrees(R_plain, R).min()) > 0.5
        or float(((s_plain.double() - scale) / scale).abs().min()) > 0.005
    )
    assert float(_degrees(R_plain, R).median()) > 2.0


def test_noisy_inliers_refit_is_accurate():
    src, dst, scale, R, _, _ = _nocs_problem(
        (8,), 2000, 0.4, seed=2, dtype=torch.float64, noise=0.002
    )
    result = ransac_umeyama(src, dst, seed=3)
    assert bool(result.success.all())
    assert float(_degrees(result.R, R).max()) < 0.5
    assert float(((result.scale - scale) / scale).abs().max()) < 0.005


def test_legacy_equals_plain_umeyama_on_all_valid_points():
    src, dst, *_ = _nocs_problem((5,), 300, 0.3, seed=4, dtype=torch.float64)
    mask = torch.rand(5, 300, generator=torch.Generator().manual_seed(5)) < 0.8
    result = ransac_umeyama(src, dst, mask=mask, legacy=True)
    expected = umeyama(src, dst, weights=mask.double())
    for got, want in zip((result.scale, result.R, result.t), expected):
        torch.testing.assert_close(got, want)
    assert torch.equal(result.inliers, mask)
    assert bool(result.success.all())
    assert torch.equal(result.iterations, torch.zeros(5, dtype=torch.long))
    torch.testing.assert_close(result.inlier_ratio, torch.ones(5, dtype=torch.float64))


def test_mask_gives_instances_different_point_counts():
    src, dst, scale, R, _, _ = _nocs_problem((3,), 600, 0.2, seed=6)
    counts = [600, 250, 40]
    mask = torch.arange(600)[None, :] < torch.tensor(counts)[:, None]
    # Invalid points may hold anything, NaN included.
    src = torch.where(mask[..., None], src, torch.nan)
    dst = torch.where(mask[..., None], dst, torch.inf)
    result = ransac_umeyama(src, dst, mask=mask, seed=7)
    assert bool(result.success.all())
    assert not bool((result.inliers & ~mask).any())
    assert float(_degrees(result.R, R).max()) < 0.5
    for b, n in enumerate(counts):
        alone = ransac_umeyama(src[b, :n], dst[b, :n], seed=8)
        assert float(_degrees(alone.R, result.R[b])) < 0.1
        ratio = float(result.inliers[b].sum()) / n
        assert math.isclose(float(result.inlier_ratio[b]), ratio, rel_tol=1e-6)


def test_same_seed_same_result_and_generator_equivalent():
    src, dst, *_ = _nocs_problem((4,), 500, 0.4, seed=9)
    a = ransac_umeyama(src, dst, seed=10)
    b = ransac_umeyama(src, dst, seed=10)
    c = ransac_umeyama(src, dst, generator=torch.Generator().manual_seed(10))
    for result in (b, c):
        assert torch.equal(a.R, result.R) and torch.equal(a.inliers, result.inliers)
        assert torch.equal(a.iterations, result.iterations)


def test_adaptive_stop_follows_the_confidence_formula():
    # Exactly 70% inliers, outliers far away: the best ratio is 0.7 once an all-inlier sample is
    # drawn, and then log(0.01) / log(1 - 0.7^5) = 25.03 -> 26 hypotheses suffice.
    n = 100
    src, dst, *_ = _nocs_problem((32,), n, 0.0, seed=13)
    dst[:, : int(0.3 * n)] += 10.0
    result = ransac_umeyama(src, dst, seed=14, chunk_size=1)
    expected = math.ceil(math.log(0.01) / math.log(1 - 0.7**5))
    assert expected == 26
    torch.testing.assert_close(result.inlier_ratio, torch.full((32,), 0.7))
    assert bool((result.iterations >= expected).all())
    # An all-inlier sample comes within 26 draws with probability 0.99.
    assert int((result.iterations == expected).sum()) >= 29
    # With chunks the stop happens at the first chunk boundary past the requirement.
    chunked = ransac_umeyama(src, dst, seed=14, chunk_size=32)
    assert (
        bool((chunked.iterations % 32 == 0).all()) and int((chunked.iterations == 32).sum()) >= 30
    )


def test_clean_data_stops_after_one_chunk_and_hard_data_runs_to_the_cap():
    src, dst, *_ = _nocs_problem((3,), 400, 0.0, seed=15)
    assert torch.equal(ransac_umeyama(src, dst, seed=16).iterations, torch.full((3,), 32))
    assert torch.equal(
        ransac_umeyama(src, dst, seed=16, chunk_size=1).iterations, torch.ones(3, dtype=torch.long)
    )
    src, dst, *_ = _nocs_problem((3,), 400, 0.85, seed=17)
    result = ransac_umeyama(src, dst, seed=18, max_iterations=100)
    assert torch.equal(result.iterations, torch.full((3,), 100))


def test_easy_instances_stop_early_while_hard_ones_continue():
    src_easy, dst_easy, *_ = _nocs_problem((2,), 500, 0.0, seed=19)
    src_hard, dst_hard, *_ = _nocs_problem((2,), 500, 0.8, seed=20)
    result = ransac_umeyama(
        torch.cat([src_easy, src_hard]), torch.cat([dst_easy, dst_hard]), seed=21
    )
    assert result.iterations.tolist()[:2] == [32, 32]
    assert min(result.iterations.tolist()[2:]) > 32


@pytest.mark.parametrize("scale", [0.05, 1.0, 20.0])
def test_threshold_is_relative_to_diameter_times_hypothesis_scale(scale):
    gen = torch.Generator().manual_seed(22)
    n = 400
    src = torch.rand(n, 3, generator=gen, dtype=torch.float64) - 0.5
    R = random_rotations((), generator=gen, dtype=torch.float64)
    dst = scale * src @ R.T + torch.tensor([0.1, -0.2, 1.5], dtype=torch.float64)
    direction = torch.randn(n, 3, generator=gen, dtype=torch.float64)
    direction = direction / direction.norm(dim=-1, keepdim=True)
    diameter = 1.2
    # 10% displaced by 0.04 x diameter x scale (inliers), 10% by 0.25 x ... (outliers).
    near, far = torch.arange(0, 40), torch.arange(40, 80)
    dst[near] += 0.04 * diameter * scale * direction[near]
    dst[far] += 0.25 * diameter * scale * direction[far]
    result = ransac_umeyama(src, dst, diameter=diameter, seed=23)
    expected = torch.ones(n, dtype=torch.bool)
    expected[far] = False
    assert torch.equal(result.inliers, expected)
    # Without the given diameter it is estimated as twice the largest radius of src (about 1.7
    # here), which moves no point across the threshold.
    assert torch.equal(ransac_umeyama(src, dst, seed=23).inliers, expected)
    # A threshold below 0.04 x diameter rejects the near points too.
    tight = ransac_umeyama(src, dst, diameter=diameter, threshold=0.02, seed=23)
    assert not bool(tight.inliers[near].any()) and bool(tight.inliers[80:].all())


def test_rigid_fit_has_unit_scale():
    gen = torch.Generator().manual_seed(24)
    R = random_rotations(4, generator=gen, dtype=torch.float64)
    t = torch.randn(4, 3, generator=gen, dtype=torch.float64)
    src = 0.2 * (torch.rand(4, 500, 3, generator=gen) - 0.5)  # a 20 cm object, metres
    dst = (src.double() @ R.transpose(-1, -2) + t[:, None, :]).float()
    outliers = torch.rand(4, 500, generator=gen) < 0.3
    dst = torch.where(outliers[..., None], dst + 0.3, dst)
    result = ransac_umeyama(src, dst, with_scale=False, seed=26)
    assert torch.equal(result.scale, torch.ones(4))
    assert bool(result.success.all()) and float(_degrees(result.R, R).max()) < 0.05
    assert torch.equal(result.inliers, ~outliers)


def test_failures_are_reported_and_never_identity():
    gen = torch.Generator().manual_seed(27)
    good_src, good_dst, *_ = _nocs_problem((1,), 300, 0.0, seed=28)
    noise_src = torch.rand(1, 300, 3, generator=gen) - 0.5
    noise_dst = torch.rand(1, 300, 3, generator=gen) * 100.0
    line = torch.linspace(0.0, 1.0, 300)[None, :, None] * torch.tensor([1.0, 2.0, 3.0])
    src = torch.cat([good_src, noise_src, line, good_src])
    dst = torch.cat([good_dst, noise_dst, line + 1.0, good_dst])
    mask = torch.ones(4, 300, dtype=torch.bool)
    mask[3, 4:] = False  # four valid points: too few for a 5-point sample
    result = ransac_umeyama(src, dst, mask=mask, seed=29, min_inlier_ratio=0.2)
    assert result.success.tolist() == [True, False, False, False]
    # Pure noise: a best estimate is kept, but its inlier ratio is below the minimum.
    assert float(result.inlier_ratio[1]) < 0.2 and bool(torch.isfinite(result.R[1]).all())
    eye = torch.eye(3)
    assert not torch.allclose(result.R[1], eye)
    # Collinear points and too few points: no estimate at all, NaN rather than identity.
    for b in (2, 3):
        assert bool(torch.isnan(result.R[b]).all()) and bool(torch.isnan(result.scale[b]))
        assert not bool(result.inliers[b].any())
    assert int(result.iterations[3]) == 0


def test_batched_leading_dimensions():
    src, dst, _, R, _, _ = _nocs_problem((2, 3), 300, 0.2, seed=30)
    result = ransac_umeyama(src, dst, seed=31)
    assert (
        result.scale.shape == (2, 3)
        and result.R.shape == (2, 3, 3, 3)
        and result.t.shape == (2, 3, 3)
    )
    assert result.inliers.shape == (2, 3, 300) and result.success.shape == (2, 3)
    assert result.iterations.shape == (2, 3) and result.iterations.dtype == torch.long
    assert float(_degrees(result.R, R).max()) < 0.5
    single = ransac_umeyama(src[1, 2], dst[1, 2], seed=32)
    assert single.R.shape == (3, 3) and single.scale.shape == ()


def test_per_instance_diameter_tensor():
    src, dst, *_ = _nocs_problem((3,), 300, 0.2, seed=33, noise=0.001)
    result = ransac_umeyama(src, dst, diameter=torch.tensor([1.7, 1.7, 0.01]), seed=34)
    # A diameter of 0.01 makes the threshold (0.1 x 0.01 x ~0.25 m) a quarter of the noise.
    assert result.success.tolist() == [True, True, False]
    assert float(result.inlier_ratio[2]) < 0.1 < 0.7 < float(result.inlier_ratio[0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"src": torch.randn(2, 50, 2)}, r"src: expected shape \(\.\.\., N, 3\)"),
        ({"dst": torch.randn(2, 40, 3)}, "src, dst: expected the same shape"),
        ({"mask": torch.ones(2, 50)}, "mask: expected a bool tensor"),
        ({"mask": torch.ones(2, 49, dtype=torch.bool)}, "mask: expected a bool tensor of shape"),
        ({"src": torch.full((2, 50, 3), float("nan"))}, "src: expected finite values at valid"),
        ({"threshold": 0.0}, "threshold"),
        ({"confidence": 1.0}, "confidence"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"min_inlier_ratio": 1.5}, "min_inlier_ratio"),
        ({"chunk_size": 0}, "chunk_size"),
        ({"diameter": -1.0}, "diameter: expected positive"),
        ({"diameter": torch.ones(3)}, "diameter: expected a number or a tensor broadcastable"),
        ({"seed": 1, "generator": torch.Generator()}, "generator, seed"),
    ],
)
def test_bad_inputs_raise(kwargs, message):
    args = {"src": torch.randn(2, 50, 3), "dst": torch.randn(2, 50, 3)} | kwargs
    with pytest.raises(ValueError, match=message):
        ransac_umeyama(**args)


def _svd_rotation(M):
    """Oracle: the determinant-corrected SVD solution of max <R, M> over SO(3), numpy float64."""
    U, S, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    return U @ np.diag([1.0, 1.0, d]) @ Vt, S[0] + S[1] + d * S[2]


def _matrices_with_singular_values(values, seed):
    gen = torch.Generator().manual_seed(seed)
    U = random_rotations(len(values), generator=gen, dtype=torch.float64)
    V = random_rotations(len(values), generator=gen, dtype=torch.float64)
    return U @ torch.diag_embed(torch.tensor(values, dtype=torch.float64)) @ V.transpose(-1, -2)


def test_closed_form_rotations_match_the_svd_oracle():
    gen = torch.Generator().manual_seed(40)
    generic = torch.randn(200, 3, 3, generator=gen, dtype=torch.float64) * 3.0
    # Planar point sets (rank 2), reflections (det < 0), and close singular values.
    special = _matrices_with_singular_values(
        [[2.0, 1.0, 0.0], [1.0, 0.4, -0.3], [1.0, 1.0, 0.2], [1.0, 0.3, -0.299], [5.0, 5.0, 5.0]],
        41,
    )
    matrices = torch.cat([generic, special])
    R, value, ambiguous = _horn_rotations(matrices.permute(1, 2, 0).contiguous())
    R = R.permute(2, 0, 1)
    assert not bool(ambiguous.any())
    for b, M in enumerate(matrices.numpy()):
        R_oracle, value_oracle = _svd_rotation(M)
        np.testing.assert_allclose(R[b].numpy(), R_oracle, atol=1e-9)
        np.testing.assert_allclose(float(value[b]), value_oracle, rtol=1e-12)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(len(R), dtype=torch.float64))


def test_ambiguous_closed_form_falls_back_to_an_optimal_rotation():
    # s2 = s3 with det < 0: every rotation about the first singular axis pair is optimal, and
    # the adjugate of Horn's matrix vanishes.
    M = _matrices_with_singular_values([[1.0, 0.5, -0.5], [2.0, 1e-12, 0.0]], 42)
    rows = M.permute(1, 2, 0).contiguous()
    _, _, ambiguous = _horn_rotations(rows)
    assert ambiguous.tolist() == [True, True]
    zero = torch.zeros(3, 2, dtype=torch.float64)
    spread = torch.eye(3, dtype=torch.float64).unsqueeze(-1).expand(3, 3, 2)
    _, R, _, valid = _similarity_from_moments(
        zero, zero, spread, spread, rows, False, torch.float64
    )
    R = R.permute(2, 0, 1)
    assert bool(valid.all())
    for b in range(2):
        _, value_oracle = _svd_rotation(M[b].numpy())
        assert math.isclose(float((R[b] * M[b]).sum()), value_oracle, rel_tol=1e-9)
        torch.testing.assert_close(R[b] @ R[b].T, torch.eye(3, dtype=torch.float64))


@pytest.mark.parametrize("dtype", DTYPES)
def test_refit_equals_umeyama_on_the_returned_inliers(dtype):
    src, dst, *_ = _nocs_problem((6,), 800, 0.3, seed=43, dtype=dtype, noise=0.003)
    result = ransac_umeyama(src, dst, seed=44)
    scale, R, t = umeyama(src, dst, weights=result.inliers.to(dtype))
    tolerance = {torch.float32: 1e-4, torch.float64: 1e-10}[dtype]
    torch.testing.assert_close(result.scale, scale, rtol=tolerance, atol=0)
    torch.testing.assert_close(result.R, R, rtol=0, atol=tolerance)
    torch.testing.assert_close(result.t, t, rtol=0, atol=tolerance)


def test_cpu_blocks_do_not_change_the_result(monkeypatch):
    src, dst, *_ = _nocs_problem((5,), 700, 0.5, seed=45)
    mask = torch.rand(5, 700, generator=torch.Generator().manual_seed(46)) < 0.9
    whole = ransac_umeyama(src, dst, mask=mask, seed=47)
    monkeypatch.setattr(ransac, "_CPU_BLOCK_ELEMENTS", 1)
    one_by_one = ransac_umeyama(src, dst, mask=mask, seed=47)
    for name in ("scale", "R", "t", "inliers", "iterations", "success"):
        assert torch.equal(getattr(whole, name), getattr(one_by_one, name)), name
