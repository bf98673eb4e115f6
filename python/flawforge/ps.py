"""Photometric stereo on numpy arrays.

    r = flawforge.ps.solve(images, lights, solver="robust", material=None, mask=None)
    r["normal"], r["albedo"], r["residual"], r["confidence"], r["valid"]
    height = flawforge.ps.integrate(r["normal"], method="poisson", mask=mask)
    capture = flawforge.ps.read_capture("capture_dir")   # DiLiGenT folder or rig.yaml

`images` is a list of (H, W) or (H, W, 3) arrays, or one (N, H, W[, 3]) array,
one per light: float32 linear values (read in place, no copy, when grey and
C-contiguous), uint16 codes (full scale 1, read in place), uint8 or float64
(converted). `lights` is (N, 3): unit directions toward each light in the
camera frame (x right, y up, z toward the camera). Solvers: "lambertian",
"robust" (drops shadows and highlights) and "material" (fits the part's BSDF;
`material` is a material file, or a scene or rig.yaml with a `material:`
section). Normals come back (H, W, 3) as (x, y, z), zero where unsolved.
"""

from ._core.ps import integrate, read_capture, solve

__all__ = ["solve", "integrate", "read_capture"]
