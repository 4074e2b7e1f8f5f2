"""Column layout of the packed scene arrays shared by the Python front end and the kernels.

A scene is packed into a handful of plain arrays so that one compiled call advances it:

- ``Y``      ``(n, 2, d)`` state: ``Y[i, 0]`` = x_i, ``Y[i, 1]`` = v_i; its flat form is the solver
  interface's ``[x1, v1, x2, v2, ...]``.
- ``pp``     ``(PP_ROWS, n)`` per-particle parameters, a row per parameter (below): a loop over
  the particles reads only the parameters it uses, contiguously.
- ``g``      ``(3,)`` gravitational acceleration (m/s^2); only the first ``d`` entries are used.
- ``flags``  ``(N_FLAGS,)`` int64 switches: a force whose flag is 0 costs nothing.
- ``ctrl``   ``(n, d)`` control force (N), set from outside between steps.
- ``sp_ij``  ``(n_springs, 2)`` int64 spring end points; ``sp_par`` ``(SP_ROWS, n_springs)``,
  a row per parameter like ``pp`` (the spring loops vectorise over its rows), then the rows the
  implicit solve fills at each step's start with each spring's Jacobian blocks.
- ``vort``   ``(n_vortices, VX_COLS)`` vortex / tornado rows.
- ``planes`` ``(n_planes, PL_COLS)`` collision planes (unit normals).
- ``work``   ``(WORK_ROWS, n, 2, d)`` scratch states owned by the system (no allocation per step).
- ``fxv``    ``(3, n, d)`` force accumulator, then contiguous copies of x and v for a user field.

numba freezes these integers into the compiled kernels; ``sim.kernels._cache`` drops the cached
kernels whenever any file here changes.
"""

# rows of ``pp`` (one entry per particle each)
PP_M = 0  # mass (kg), inf for a pinned particle
PP_MINV = 1  # inverse mass (1/kg), 0 for a pinned particle
PP_DRAG = 2  # viscous drag coefficient k (kg/s), f = -k v
PP_QB = 3  # q*B (C*T), three rows; in 2-D only the out-of-plane row PP_QB + 2 is used
PP_ROWS = 6

# switches in ``flags``
F_GRAVITY = 0
F_DRAG = 1
F_MAGNETIC = 2
F_CONTROL = 3
N_FLAGS = 8

# rows of ``sp_par`` (one entry per spring each)
SP_KS = 0  # stiffness (N/m)
SP_KD = 1  # damping (kg/s)
SP_REST = 2  # rest length (m)
SP_PARAMS = 3  # the rows above: what a force packs
# written by the implicit solve from the state at each step's start, read by its CG iterations
# (sim.kernels.record.SpringJacobians): never parameters, never read before they are written
SP_U = 3  # unit direction of x_i - x_j, three rows (d used)
SP_K_AXIAL = 6  # -dF/dx along it (N/m)
SP_K_TRANSVERSE = 7  # -dF/dx across it (N/m)
SP_A_AXIAL = 8  # the system matrix's block along it, h kd + h^2 k_axial (kg)
SP_A_TRANSVERSE = 9  # and across it, h^2 k_transverse (kg)
SP_ROWS = 10

# vortex columns of ``vort``: centre (3), unit axis (3), magnitude, tightness, pull, core radius
VX_C = 0
VX_AXIS = 3
VX_MAG = 6
VX_TIGHT = 7
VX_PULL = 8
VX_CORE = 9
VX_COLS = 10

# plane columns of ``planes``: point (3), unit normal (3), restitution, friction, eps, rest speed
PL_P = 0
PL_N = 3
PL_KR = 6
PL_KF = 7
PL_EPS = 8
PL_REST = 9
PL_COLS = 10

# rows of ``work``
W_Y0 = 0  # state at the start of the step (restored on divergence)
W_K1 = 1
W_K2 = 2
W_K3 = 3
W_K4 = 4
W_TMP = 5
W_YNEW = 6  # an adaptive method's trial state (its stages have a scratch array of their own)
W_CONTACTS = 7  # the step's contact list, particle indices (sim.kernels.contact.list_contacts)
WORK_ROWS = 8

# integrator codes
M_EULER = 0
M_SYMPLECTIC_EULER = 1
M_MIDPOINT = 2
M_RK4 = 3
M_VERLET = 4
M_IMPLICIT_EULER = 5
M_RK45 = 6  # adaptive: error control, see sim.kernels.steps.advance_adaptive
M_DOP853 = 7  # adaptive, 8th order: sim.kernels.dop853
M_YOSHIDA4 = 8  # 4th-order symplectic: three velocity Verlet steps (Yoshida's triple jump)
M_BLANES_MOAN4 = 9  # 4th-order symplectic: Blanes & Moan's 7 kicks and 6 drifts

# status codes returned by the advance kernels
OK = 0
DIVERGED = 1
STEP_UNDERFLOW = 2
STEP_LIMIT = 3

#: the least step (s) the adaptive methods take at time t is ``LEAST_STEP * max(1, |t|)``: a
#: shorter one is lost in the round-off of t (the kernel then stops with STEP_UNDERFLOW)
LEAST_STEP = 1e-14
