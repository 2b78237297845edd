"""Named numerical tolerances, in one place (as trimesh's constants.py).

All are relative to quantities of order one: wrenches are unit forces with torques divided by
the torque scale, so every coordinate of a primitive wrench lies in [-1, 1].
"""

# A barycentric / cone coordinate must exceed this to count as strictly positive. Points closer
# than this to a hyperplane are on it, hence in neither C1 nor C2 (strictness of force closure).
CLASSIFY_TOL = 1e-10

# Algorithm 1's screen before the exact classification (alg1.classify_against_cone) passes a
# point within this much of each test, so that its own rounding never drops a point the exact
# test keeps.
CONE_SCREEN_SLACK = 1e-9

# A grasp is force closure when its largest-ball radius exceeds this: the origin must be
# strictly inside the hull, not on a facet.
FC_TOL = 1e-12

# A facet of CH(S ∪ {O}) passes through the origin when |offset| is below this.
ORIGIN_FACET_TOL = 1e-10

# Algorithm 2 accepts a swap only when quality grows by more than this relative amount, so that
# rounding can never make it cycle between equal grasps.
IMPROVE_RTOL = 1e-12

# Algorithm 2's "best" treats swaps within twice this relative amount of the best one as tied,
# and takes the lowest point index among them (frictional: then the lowest slot). Below
# IMPROVE_RTOL, so a tied swap still improves.
TIE_RTOL = 1e-13

# A frictional Algorithm 2 candidate whose cut bound (the support of its wrenches along facet
# normals of earlier candidates' hulls) is below the quality to beat by more than this relative
# amount gets no hull: far outside rounding, and far above TIE_RTOL, so no tie is cut.
CUT_RTOL = 1e-8

# Frictional Algorithm 2 makes a candidate's bound exact (over every direction) only when its
# upper bound from fewer directions is within this of the best bound left: the two come from
# different compiled kernels, which may round a support differently in the last bit (1e-16).
BOUND_SLACK = 1e-12

# Frictional Algorithm 2's proofs that a candidate loses (polar_ascent): a wrench is on the face
# of the polar being walked when w·x is within this of 1 (the polar's scale: |x| ~ 1/Q); a newly
# active wrench joins the face's span when its part outside the span exceeds this times its
# norm; a wrench blocks a step along d when w·d exceeds this times |d| (the face's own: about
# 1e-17). None decides a result: every proof is checked against the wrenches themselves.
ASCENT_ACTIVE_TOL = 1e-9
ASCENT_FACE_RTOL = 1e-9
ASCENT_BLOCK_TOL = 1e-12

# Frictional Algorithm 2's first pass over every candidate runs in float32 (the exact bounds in
# float64): its bounds are raised by this times the largest wrench norm, ten times float32's
# rounding of a support, so that they stay upper bounds on the exact ones.
F32_BOUND_RTOL = 1e-5

# A facet of an unmerged Qhull hull is a supporting hyperplane when no point lies further than
# this outside it (Qhull's own merged hulls measure about 1e-15 here).
SUPPORT_TOL = 1e-12

# Singular values below this (relative to the largest) mean a wrench set does not span R^6.
RANK_RTOL = 1e-10

# Contact regions: the kernel's necessary condition for a zone (the mean of its inequalities)
# passes a point within this much, so that rounding never drops a point the exact host test
# would keep. The exact test itself has no tolerance.
ZONE_SCREEN_SLACK = 1e-9
