"""flawforge: synthetic images of defective parts, from Python.

    import flawforge
    recipe = flawforge.Recipe("examples/quickstart.yaml")
    s = recipe.sample(0)          # dict: image, linear, mask, masks, depth, layers, record
    recipe.generate("out", threads=2, progress=lambda done, total: None)

    scene = flawforge.render("examples/blade_scene.yaml")   # one image per light + layers
    r = flawforge.ps.solve(scene["images"], scene["light_directions"])
    height = flawforge.ps.integrate(r["normal"], mask=scene["mask"])

flawforge.read_image(path) reads any image flawforge writes (PNG 8/16-bit,
EXR) unchanged. Images are numpy arrays (H, W) or (H, W, 3) in RGB order; normal maps hold
(x, y, z). Errors raise flawforge.Error, whose `what`, `where` and `fix`
say what went wrong, where, and how to fix it. Work runs with the GIL
released. flawforge.torch holds a PyTorch dataset that generates samples on
demand (imported on its own, so that this package does not need torch).
"""

from . import _core
from ._core import Error, Recipe, __version__, read_image, render
from . import ps

__all__ = ["Error", "Recipe", "read_image", "render", "ps", "__version__"]
