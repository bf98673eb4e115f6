"""flawforge.ps: solve and integrate on numpy arrays."""

import numpy as np
import pytest

import flawforge


def ring_lights(n=8, elevation_deg=45.0):
    el = np.radians(elevation_deg)
    az = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el),
                     np.full(n, np.sin(el))], axis=1)


def dome(size=64, radius=0.45):
    """Unit normals (x, y, z) of a sphere seen from above (y up), and a mask
    where every ring light sees the surface (tilt under 37 degrees)."""
    c = (size - 1) / 2.0
    cols, rows = np.meshgrid(np.arange(size), np.arange(size))
    x = (cols - c) / size
    y = -(rows - c) / size
    r2 = x * x + y * y
    mask = r2 < (0.6 * radius) ** 2
    z = np.sqrt(np.clip(radius * radius - r2, 0.0, None))
    n = np.stack([x, y, z], axis=-1) / radius
    n[~mask] = (0.0, 0.0, 1.0)
    return n.astype(np.float32), mask


def lambertian_images(normals, lights, albedo=0.7):
    shading = np.clip(np.einsum("hwc,nc->nhw", normals, lights), 0.0, None)
    return (albedo * shading).astype(np.float32)


def angular_error_deg(a, b, mask):
    dot = np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)
    return np.degrees(np.arccos(dot[mask]))


@pytest.mark.parametrize("solver", ["lambertian", "robust"])
def test_solve_recovers_the_normals_of_a_lambertian_dome(solver):
    normals, mask = dome()
    lights = ring_lights()
    images = lambertian_images(normals, lights)
    r = flawforge.ps.solve(images, lights, solver=solver, mask=mask)
    assert r["normal"].shape == (64, 64, 3) and r["normal"].dtype == np.float32
    err = angular_error_deg(r["normal"], normals, mask)
    assert err.max() < 0.05
    assert np.abs(r["albedo"][mask] - 0.7).max() < 1e-3
    assert (r["valid"][mask] == 255).all() and (r["valid"][~mask] == 0).all()
    assert r["residual"].shape == (64, 64)


def test_a_list_and_uint16_codes_give_the_same_normals():
    normals, mask = dome()
    lights = ring_lights()
    images = lambertian_images(normals, lights)
    as_float = flawforge.ps.solve(list(images), lights, solver="lambertian", mask=mask)
    codes = np.round(images * 65535).astype(np.uint16)
    as_codes = flawforge.ps.solve(codes, lights, solver="lambertian", mask=mask)
    err = angular_error_deg(as_float["normal"], as_codes["normal"], mask)
    assert err.max() < 0.05


def test_colour_images_give_rgb_albedo():
    normals, mask = dome()
    lights = ring_lights()
    grey = lambertian_images(normals, lights, albedo=1.0)
    rgb = np.stack([grey * 0.8, grey * 0.5, grey * 0.2], axis=-1)
    r = flawforge.ps.solve(rgb, lights, solver="lambertian", mask=mask)
    assert r["albedo"].shape == (64, 64, 3)
    assert np.allclose(r["albedo"][mask].mean(axis=0), [0.8, 0.5, 0.2], atol=1e-3)


def test_integrate_recovers_a_height_field():
    size = 64
    cols, rows = np.meshgrid(np.arange(size, dtype=np.float64), np.arange(size, dtype=np.float64))
    # z(col, row) = a smooth bump, in pixels; y is up, so dz/dy = -dz/drow.
    z = 3.0 * np.exp(-((cols - 32) ** 2 + (rows - 30) ** 2) / 120.0)
    dz_dcol = np.gradient(z, axis=1)
    dz_drow = np.gradient(z, axis=0)
    n = np.stack([-dz_dcol, dz_drow, np.ones_like(z)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    for method in ("poisson", "frankot_chellappa"):
        h = flawforge.ps.integrate(n.astype(np.float32), method=method)
        assert h.shape == (size, size) and h.dtype == np.float32
        ref = z - z.mean()
        assert np.sqrt(np.mean((h - ref) ** 2)) < 0.05 * np.ptp(z)


def test_bad_input_is_a_flawforge_error():
    normals, mask = dome()
    lights = ring_lights()
    images = lambertian_images(normals, lights)
    with pytest.raises(flawforge.Error) as e:
        flawforge.ps.solve(images, lights[:, :2])
    assert "(N, 3)" in e.value.what
    with pytest.raises(flawforge.Error):
        flawforge.ps.solve(images[:5], lights)  # 5 images, 8 lights
    with pytest.raises(flawforge.Error) as e:
        flawforge.ps.solve(images, lights, solver="magic")
    assert e.value.fix
    with pytest.raises(flawforge.Error):
        flawforge.ps.solve(images.astype(np.int64), lights)
    with pytest.raises(flawforge.Error):
        flawforge.ps.integrate(np.zeros((4, 4), np.float32))
    with pytest.raises(flawforge.Error):
        flawforge.ps.integrate(normals, method="guess")
