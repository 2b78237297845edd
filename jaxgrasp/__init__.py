"""jaxgrasp: force-closure grasps on discretised 3-D objects (Roa & Suárez, IROS 2007).

The whole public API::

    obj = load_object("knight")                   # "box", a mesh or point-cloud file, a Trimesh
    model = ContactModel(fingers=7, mu=0.0, cone_edges=8)
    fc = find_fc_grasps(obj, model, restarts=64)  # Algorithm 1
    opt = optimize(obj, model, fc.grasps)         # Algorithm 2
    res = synthesize(obj, model, restarts=64)     # both: res.summary(), .statistics(), .save()
    reg = contact_regions(obj, model, opt.grasps, ratio=0.5)  # where each finger may land
    quality(obj, model, grasps); is_force_closure(obj, model, grasps)
    force_directions(obj, model, contacts); grasp_wrenches(obj, model, grasp)
    sweep(sweep_grid(["knight"], ["7:0", "4:0.2:8"], ["best"], "0:4", 32), "sweep/")
    plot_results("sweep/", "figures/"); show_grasp("result.json", 0, "grasp.png")
    sim = simulate(obj, model, opt.grasps)          # MuJoCo: do they hold? (the sim extra)

Float64 is used throughout: each call turns on jax_enable_x64 for its own duration only.
Everything else lives in jaxgrasp._src and is private.
"""

from jaxgrasp._src.alg1 import FCResult, find_fc_grasps
from jaxgrasp._src.alg2 import OptResult, optimize
from jaxgrasp._src.compilation import enable_persistent_cache
from jaxgrasp._src.contact import ContactModel
from jaxgrasp._src.errors import InputError
from jaxgrasp._src.objects import CenterWarning, CentreWarning, GraspObject, load_object
from jaxgrasp._src.plots import plot_results
from jaxgrasp._src.quality import force_directions, grasp_wrenches, is_force_closure, quality
from jaxgrasp._src.regions import ContactRegions, contact_regions
from jaxgrasp._src.render import show_grasp
from jaxgrasp._src.results import SCHEMA, RunStatistics, SynthesisResult
from jaxgrasp._src.simulate import SimulationResult, UnitsWarning, simulate
from jaxgrasp._src.sweep import read_sweep_config, sweep, sweep_grid
from jaxgrasp._src.synthesize import synthesize

__version__ = "0.1.0"

__all__ = [
    "SCHEMA",
    "SimulationResult",
    "CenterWarning",
    "CentreWarning",
    "ContactModel",
    "ContactRegions",
    "FCResult",
    "GraspObject",
    "InputError",
    "OptResult",
    "RunStatistics",
    "SynthesisResult",
    "UnitsWarning",
    "contact_regions",
    "enable_persistent_cache",
    "find_fc_grasps",
    "force_directions",
    "grasp_wrenches",
    "is_force_closure",
    "load_object",
    "optimize",
    "plot_results",
    "quality",
    "read_sweep_config",
    "show_grasp",
    "simulate",
    "sweep",
    "sweep_grid",
    "synthesize",
]
