"""jaxgrasp: force-closure grasps on discretised 3-D objects (Roa & Suárez, IROS 2007).

The whole public API::

    obj = load_object("knight")                       # or "box", a mesh path, a trimesh.Trimesh
    model = ContactModel(fingers=7, mu=0.0, cone_edges=8)
    fc = find_fc_grasps(obj, model, restarts=64)      # Algorithm 1
    opt = optimize(obj, model, fc.grasps)             # Algorithm 2
    res = synthesize(obj, model, restarts=64)         # both; res.summary(), res.save(path)
    quality(obj, model, grasps); is_force_closure(obj, model, grasps)

Float64 is used throughout: each call turns on jax_enable_x64 for its own duration only.
"""

from jaxgrasp.alg1 import FCResult, find_fc_grasps
from jaxgrasp.alg2 import OptResult, optimize
from jaxgrasp.contact import ContactModel
from jaxgrasp.errors import InputError
from jaxgrasp.objects import CentreWarning, GraspObject, load_object
from jaxgrasp.quality import cone_edges, grasp_wrenches, is_force_closure, quality
from jaxgrasp.synthesize import SCHEMA, SynthesisResult, synthesize

__version__ = "0.1.0"

__all__ = [
    "CentreWarning", "ContactModel", "FCResult", "GraspObject", "InputError", "OptResult",
    "SCHEMA", "SynthesisResult", "cone_edges", "find_fc_grasps", "grasp_wrenches",
    "is_force_closure", "load_object", "optimize", "quality", "synthesize",
]
