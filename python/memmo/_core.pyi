"""Type stubs of memmo._core (the Rust extension), generated from its introspection by
tests/python/test_package_stubs.py --write; do not edit by hand. Arrays are numpy float64."""

from typing import Any

class ActionData:
    """Buffers of an integrated action model."""
    Fu: Any
    Fx: Any
    Lu: Any
    Luu: Any
    Lx: Any
    Lxu: Any
    Lxx: Any
    cost: Any
    differential: Any
    xnext: Any
    ...

class ActivationBounds:
    """Bounds of a barrier activation."""
    def __init__(self, lb: Any, ub: Any) -> None: ...
    lb: Any
    ub: Any
    ...

class ActivationModel2NormBarrier(ActivationModelAbstract):
    """`0.5 (|r| - alpha)^2` inside the ball of radius alpha."""
    def __init__(self, nr: Any, alpha: Any = ...) -> None: ...
    ...

class ActivationModelAbstract:
    """Base class of activation models."""
    def evaluate(self, r: Any) -> Any:
        """`(value, Ar, diag(Arr))` at `r`."""
    nr: Any
    ...

class ActivationModelQuad(ActivationModelAbstract):
    """`0.5 |r|^2`."""
    def __init__(self, nr: Any) -> None: ...
    ...

class ActivationModelQuadFlatLog(ActivationModelAbstract):
    """`log(1 + |r|^2 / alpha)`."""
    def __init__(self, nr: Any, alpha: Any = ...) -> None: ...
    ...

class ActivationModelQuadraticBarrier(ActivationModelAbstract):
    """`0.5 |min(r - lb, 0)|^2 + 0.5 |max(r - ub, 0)|^2`."""
    def __init__(self, bounds: Any) -> None: ...
    ...

class ActivationModelSmooth1Norm(ActivationModelAbstract):
    """`sum sqrt(r_i^2 + eps)`."""
    def __init__(self, nr: Any, eps: Any = ...) -> None: ...
    ...

class ActivationModelSmooth2Norm(ActivationModelAbstract):
    """`sqrt(|r|^2 + eps)`."""
    def __init__(self, nr: Any, eps: Any = ...) -> None: ...
    ...

class ActivationModelWeightedQuad(ActivationModelAbstract):
    """`0.5 r^T diag(w) r`."""
    def __init__(self, weights: Any) -> None: ...
    ...

class ActivationModelWeightedQuadraticBarrier(ActivationModelAbstract):
    """Weighted quadratic barrier."""
    def __init__(self, bounds: Any, weights: Any) -> None: ...
    ...

class ActuationModelFloatingBase:
    """Free-flyer base unactuated."""
    def __init__(self, state: Any) -> None: ...
    nu: Any
    ...

class ActuationModelFull:
    """Every degree of freedom actuated."""
    def __init__(self, state: Any) -> None: ...
    nu: Any
    ...

class Capsule:
    """A capsule (segment + radius) on a body or fixed in the world."""
    axis: Any
    @staticmethod
    def between_frames(model: Any, frame_a: Any, frame_b: Any, radius: Any) -> Any:
        """Axis joining the origins of two frames of the same body."""
    @staticmethod
    def fixed(a: Any, b: Any, radius: Any) -> Any:
        """Axis `[a, b]` fixed in the world."""
    joint: Any
    @staticmethod
    def on_frame(model: Any, frame: Any, a: Any, b: Any, radius: Any) -> Any:
        """Axis `[a, b]` given in the coordinates of `frame`."""
    radius: Any
    @staticmethod
    def vertical_pole(x: Any, y: Any, z_min: Any = ..., z_max: Any = ..., radius: Any = ...) -> Any:
        """A vertical pole at `(x, y)` from `z_min` to `z_max`."""
    ...

class CoPSupport:
    """The CoP support region of a rectangular sole."""
    def __init__(self, rot: Any, box_: Any) -> None: ...
    A: Any
    lb: Any
    ub: Any
    ...

class ContactModel3D(ContactModelAbstract):
    """A rigid 3D point contact."""
    def __init__(self, state: Any, frame_id: Any, xref: Any, reference: Any = ..., nu: Any = ..., gains: Any = ...) -> None: ...
    ...

class ContactModel6D(ContactModelAbstract):
    """A rigid 6D contact holding a frame at a placement."""
    def __init__(self, state: Any, frame_id: Any, pref: Any, reference: Any = ..., nu: Any = ..., gains: Any = ...) -> None: ...
    ...

class ContactModelAbstract:
    """Base class of rigid contacts."""
    frame_id: Any
    nc: Any
    ...

class ContactModelMultiple:
    """A named set of contacts."""
    def __init__(self, state: Any, nu: Any = ...) -> None: ...
    def add_contact(self, name: Any, contact: Any, active: Any = ...) -> Any:
        """Adds a named contact (only before use by an action model)."""
    def change_contact_status(self, name: Any, active: Any) -> Any:
        """Activates or deactivates a contact."""
    ...

class CostModelResidual:
    """A residual with an activation."""
    def __init__(self, state: Any, a: Any, b: Any = ...) -> None: ...
    ...

class CostModelSum:
    """A named sum of weighted costs."""
    def __init__(self, state: Any, nu: Any = ...) -> None: ...
    def add_cost(self, name: Any, cost: Any, weight: Any, active: Any = ...) -> Any:
        """Adds a named term (only before the sum is used by an action model)."""
    def change_cost_status(self, name: Any, active: Any) -> Any:
        """Switches a term on or off."""
    def is_active(self, name: Any) -> Any:
        """Whether the term is active."""
    names: Any
    nu: Any
    def set_reference(self, name: Any, value: Any) -> Any:
        """Sets the reference of the named term's residual."""
    def set_weight(self, name: Any, weight: Any) -> Any:
        """Changes a term's weight."""
    def weight(self, name: Any) -> Any:
        """The term's weight."""
    ...

class Data:
    """The workspace of the algorithms for one model."""
    J: Any
    Jcom: Any
    M: Any
    Minv: Any
    acom: Any
    com: Any
    ddq: Any
    def joint_acceleration(self, joint: Any) -> Any:
        """Spatial acceleration of joint `j` in its frame (after forward kinematics with a)."""
    def joint_placement(self, joint: Any) -> Any:
        """Placement of joint `j` in the world (after forward kinematics), 4x4."""
    def joint_velocity(self, joint: Any) -> Any:
        """Spatial velocity of joint `j` in its frame (after forward kinematics with v)."""
    tau: Any
    vcom: Any
    ...

class DifferentialActionData:
    """Buffers of a differential action model."""
    Fu: Any
    Fx: Any
    Lu: Any
    Luu: Any
    Lx: Any
    Lxu: Any
    Lxx: Any
    contact_forces: Any
    cost: Any
    xout: Any
    ...

class DifferentialActionModelAbstract:
    """Base class of differential action models."""
    def calc(self, data: Any, x: Any, u: Any = ...) -> Any:
        ...
    def calc_diff(self, data: Any, x: Any, u: Any = ...) -> Any:
        ...
    def create_data(self) -> Any:
        ...
    nu: Any
    def residual(self, data: Any, name: Any) -> Any:
        """Residual value and Jacobians `(r, Rx, Ru)` of the named cost in `data`."""
    ...

class DifferentialActionModelContactFwdDynamics(DifferentialActionModelAbstract):
    """Contact forward dynamics with costs."""
    def __init__(self, state: Any, actuation: Any, contacts: Any, costs: Any, damping: Any = ..., enable_force: Any = ...) -> None: ...
    ...

class DifferentialActionModelFreeFwdDynamics(DifferentialActionModelAbstract):
    """Free forward dynamics with costs."""
    def __init__(self, state: Any, actuation: Any, costs: Any) -> None: ...
    ...

class IntegratedActionModelEuler:
    """Euler-integrated action model."""
    def __init__(self, dam: Any, dt: Any = ...) -> None: ...
    def calc(self, data: Any, x: Any, u: Any = ...) -> Any:
        """Running step (`u` given) or terminal cost (`u = None`)."""
    def calc_diff(self, data: Any, x: Any, u: Any = ...) -> Any:
        ...
    def create_data(self) -> Any:
        ...
    differential: Any
    dt: Any
    nu: Any
    def quasi_static(self, data: Any, x: Any, maxiter: Any = ..., tol: Any = ...) -> Any:
        """Quasi-static control at `x` (zero velocity)."""
    ...

class Library:
    """A trajectory library read from Parquet (`Library.open(path)`), validated."""
    def __len__(self, /) -> Any:
        """Return len(self)."""
    ids: Any
    def index(self, scaling: Any = ...) -> Any:
        """The K-D tree over the successful rows' keys."""
    meta: Any
    n_ok: Any
    @staticmethod
    def open(path: Any) -> Any:
        """Opens and validates a library file."""
    def record(self, id: Any) -> Any:
        """One row as a dict (numpy arrays; `xs`/`us` None for a failed task)."""
    def thetas(self) -> Any:
        """`(ids, thetas)` of the successful rows."""
    ...

class LocomotionHorizon:
    """The receding-horizon helper of the walking problems (thesis Alg. 2)."""
    def footstep(self, j: Any) -> Any:
        """Footstep `j`: `(foot, 4x4 placement)`."""
    def knot(self, k: Any) -> Any:
        """Knot `k` of the timeline (phase, contacts, references, force references)."""
    def knots(self, first: Any, count: Any) -> Any:
        """Knots `first .. first + count`."""
    next_knot: Any
    def recede(self, problem: Any) -> Any:
        """One receding step on `problem` (a memmo.ShootingProblem): circular-append the model of
`next_knot`, replace the terminal model; returns the appended knot."""
    def running_model(self, k: Any) -> Any:
        """The running model of timeline knot `k`."""
    schedule: Any
    def stop(self) -> Any:
        """Stop walking after the step in progress at `next_knot` (Alg. 2's IsWalking = False)."""
    def terminal_model(self, k: Any) -> Any:
        """The terminal model of a horizon ending at timeline knot `k`."""
    ...

class Memory:
    """The memory of motion over a library: `Memory.open(path, scaling=None, pole=None)`, then
`query(target, x0=None, k=1, refine_iters=2)`."""
    def __len__(self, /) -> Any:
        """Return len(self)."""
    collision_alpha: Any
    def hand_position(self, x: Any) -> Any:
        """World position of the hand at a state."""
    meta: Any
    def min_clearance(self, xs: Any) -> Any:
        """Smallest forearm-pole surface distance along a state trajectory (T + 1, nx)."""
    def nearest(self, target: Any, k: Any = ..., pole: Any = ...) -> Any:
        """The `k` nearest `(id, distance)` without refinement (`pole` as in `query`)."""
    @staticmethod
    def open(path: Any, scaling: Any = ..., pole: Any = ..., threads: Any = ..., trajectory: Any = ...) -> Any:
        """Opens a library as a memory (validates it, builds the K-D tree and the refinement OCP).
`threads`: threads of one refinement (the knots in parallel; same results).
`trajectory`: the stored trajectory it returns, `"optimized"` (the plan solved offline,
where the library has one) or `"planned"`."""
    optimized_count: Any
    pole: Any
    pole_range: Any
    def query(self, target: Any, x0: Any = ..., k: Any = ..., refine_iters: Any = ..., pole: Any = ...) -> Any:
        """Nearest library trajectories refined by `refine_iters` FDDP iterations of the avoid OCP
from `x0` (default: the library's initial state); the best of `k` is returned. In a
library over a pole range, `pole=(x, y)` is the current pole (task frame; the
refinement OCP has it), or `target` is the whole key `(x, y, z, pole x, pole y)`."""
    def refine(self, target: Any, xs: Any, us: Any, x0: Any = ..., iters: Any = ..., pole: Any = ...) -> Any:
        """Refines a given warm start `(xs, us)` (xs[0] replaced by x0) by `iters` iterations
(`pole` as in `query`)."""
    def solve_static(self, target: Any, x0: Any = ..., maxiter: Any = ..., pole: Any = ...) -> Any:
        """Solves the OCP from the static warm start (x0 repeated, gravity / quasi-static torque;
`pole` as in `query`)."""
    stored_trajectory: Any
    def trajectory(self, id: Any) -> Any:
        """The stored `(xs, us)` of a task."""
    def warm_start_cost(self, id: Any, target: Any, x0: Any = ..., pole: Any = ...) -> Any:
        """Cost of a stored trajectory (with `x0` as first state) under the OCP for `target`
(`pole` as in `query`)."""
    def world_target(self, target: Any) -> Any:
        """The world-frame hand target of a task key (or of its first three entries)."""
    x0: Any
    ...

class MemoryAcceptanceDecision:
    """Alg. 3's decision: `accepted`, `memory_cost`, `current_cost`, and the warm start to solve
from (`xs`, `us`, first state measured)."""
    accepted: Any
    current_cost: Any
    memory_cost: Any
    us: Any
    xs: Any
    ...

class MemoryClient:
    """A client of `memory-server`: `MemoryClient("127.0.0.1:50051")`, then `health()`, `info()`,
`query(target, x0=None, k=1, refine_iters=2, library=None, deadline=None, diagnostics=False)`
and `reload(library=None, path=None)`. Server errors raise `MemoryServiceError` with the
gRPC status in `.code`. Calls release the GIL and may come from several threads at once."""
    def __init__(self, address: Any, token: Any = ..., token_file: Any = ..., timeout: Any = ...) -> None: ...
    address: Any
    def health(self) -> Any:
        """Liveness and load: a dict with `status` ('SERVING' or 'NOT_SERVING' while draining),
`libraries`, `workers`, `busy_workers`, `queue_depth`, `queue_capacity`, `uptime_s`."""
    def info(self) -> Any:
        """The libraries (name, path, model, dimensions, generation, metadata, x0) and the
server's limits."""
    def query(self, target: Any, x0: Any = ..., k: Any = ..., refine_iters: Any = ..., library: Any = ..., deadline: Any = ..., diagnostics: Any = ..., pole: Any = ...) -> Any:
        """The nearest library trajectories refined by `refine_iters` FDDP iterations from `x0`
(default: the library's initial state); the best of `k`. `deadline` in seconds. `pole`:
the current pole axis for a library over a pole range (appended to the key)."""
    def reload(self, library: Any = ..., path: Any = ...) -> Any:
        """Swaps a library file in on the server (`path` None: reload its current file). A file
that does not load raises (INVALID_ARGUMENT or NOT_FOUND) and the old library stays."""
    ...

class MemoryResult:
    """The answer of a memory query (or a solve): numpy `xs`, `us` and scalars."""
    candidates: Any
    converged: Any
    cost: Any
    distance: Any
    ffeas: Any
    iterations: Any
    neighbour: Any
    stop: Any
    timings: Any
    us: Any
    xs: Any
    ...

class MemoryServerResult:
    """The memory server's answer: numpy `xs` (T + 1, nx), `us` (T, nu) and scalars."""
    candidates: Any
    converged: Any
    cost: Any
    distance: Any
    ffeas: Any
    final_hand: Any
    generation: Any
    iterations: Any
    library: Any
    min_clearance: Any
    neighbour: Any
    neighbour_theta: Any
    stop: Any
    target_world: Any
    timings: Any
    us: Any
    xs: Any
    ...

class MemoryServiceError:
    """An error status from the memory server. Attributes: `code` (the gRPC status name, e.g. 'RESOURCE_EXHAUSTED', 'INVALID_ARGUMENT', 'NOT_FOUND', 'DEADLINE_EXCEEDED', 'UNAVAILABLE'), `code_value` (its number) and `message`."""
    ...

class Model:
    """A multibody model (immutable)."""
    armature: Any
    def create_data(self) -> Any:
        """A new workspace for this model."""
    effort_limit: Any
    def exist_frame(self, name: Any) -> Any:
        """True when a frame of this name exists."""
    def exist_joint(self, name: Any) -> Any:
        """True when a joint of this name exists."""
    def fingerprint(self) -> Any:
        """A fingerprint of the model (hex)."""
    def frame_id(self, name: Any) -> Any:
        """Index of a frame by name (`KeyError` when unknown)."""
    def frame_local_placement(self, frame: Any) -> Any:
        """Placement of a frame in its parent joint frame (4x4)."""
    frame_names: Any
    frame_parent_frames: Any
    frame_parent_joints: Any
    frame_types: Any
    @staticmethod
    def from_urdf(path: Any, srdf: Any = ..., free_flyer: Any = ..., locked_joints: Any = ..., reference: Any = ...) -> Any:
        """Builds a model from a URDF file (optionally an SRDF, a free-flyer root, and joints locked
at a reference configuration)."""
    @staticmethod
    def from_urdf_string(xml: Any, free_flyer: Any = ...) -> Any:
        """Builds a model from URDF text."""
    gravity: Any
    idx_qs: Any
    idx_vs: Any
    def inertia(self, joint: Any) -> Any:
        """`(mass, lever, inertia 3x3)` of the bodies attached to a joint."""
    def joint_id(self, name: Any) -> Any:
        """Index of a joint by name (`KeyError` when unknown)."""
    def joint_placement(self, joint: Any) -> Any:
        """Placement of a joint in its parent joint frame (4x4)."""
    joint_types: Any
    lower_position_limit: Any
    name: Any
    names: Any
    nframes: Any
    njoints: Any
    nq: Any
    nqs: Any
    nv: Any
    nvs: Any
    parents: Any
    def reduced(self, locked_joints: Any, reference: Any = ...) -> Any:
        """Returns a copy of this model with some joints locked at `reference`."""
    reference_configurations: Any
    rotor_gear_ratio: Any
    rotor_inertia: Any
    def total_mass(self) -> Any:
        """Total mass."""
    upper_position_limit: Any
    velocity_limit: Any
    ...

class MujocoPlant:
    """The MuJoCo plant of a memmo preset (the closed loop's simulated robot), in memmo's state
coordinates: `x = (q, v)` with Pinocchio's joint order, quaternion `xyzw` and base velocity in
the base frame."""
    def __init__(self, model: Any, pole: Any = ..., floor: Any = ..., timestep: Any = ...) -> None: ...
    def bias_forces(self) -> Any:
        """The bias forces `C(q, v) v + g(q)` mapped to memmo's coordinates (the generalised
gravity at zero velocity)."""
    def body_position(self, name: Any) -> Any:
        """World position of a URDF link or joint frame."""
    def center_of_mass(self) -> Any:
        """Centre of mass (world)."""
    def contacts(self) -> Any:
        """Contacts of the last step: `{"body_floor", "robot_pole", "sole_floor"}`."""
    effort_limits: Any
    def forward(self) -> Any:
        """Recomputes the kinematics and dynamics of the current state."""
    def mass_matrix(self) -> Any:
        """The joint-space inertia matrix (with armature) in memmo's coordinates."""
    nu: Any
    nx: Any
    def set_external_wrench(self, body: Any, force: Any, torque: Any = ...) -> Any:
        """An external force and torque (world frame, at the body's centre of mass)."""
    def set_state(self, x: Any) -> Any:
        """Writes the state (and updates the kinematics)."""
    def state(self) -> Any:
        """The state `x = (q, v)`."""
    def step(self, tau: Any, n: Any = ...) -> Any:
        """Applies the torques (one per motor, memmo's joint order) for `n` steps."""
    time: Any
    timestep: Any
    def to_xml(self) -> Any:
        """The compiled model as MJCF text."""
    def total_mass(self) -> Any:
        """Total mass of the moving bodies."""
    ...

class OcpCollision:
    """The forearm-pole collision pair of an avoid problem."""
    def clearances(self, xs: Any) -> Any:
        """Signed surface distances capsule - pole along a state trajectory."""
    def min_clearance(self, xs: Any) -> Any:
        """Minimum signed surface distance along a trajectory."""
    pole: Any
    residual: Any
    threshold: Any
    ...

class OcpCosts:
    """Named handles on the cost sums of every knot of a built problem (`knot = T` is the terminal
knot; `knot=None` means every knot that has the term)."""
    T: Any
    def change_cost_status(self, name: Any, active: Any, knot: Any = ...) -> Any:
        """Switches a term on or off (every knot, or one); returns the number of knots changed."""
    def is_active(self, name: Any, knot: Any) -> Any:
        """Whether the term is active at a knot."""
    names: Any
    def names_at(self, knot: Any) -> Any:
        """Names of the terms of one knot."""
    def reference(self, name: Any, knot: Any) -> Any:
        """The reference of a term's residual at a knot (None when it has none)."""
    def set_reference(self, name: Any, value: Any, knot: Any = ...) -> Any:
        """Sets the reference of a term's residual (every knot, or one): 3-vector, 4x4 placement,
3x3 rotation, or the residual's own layout."""
    def set_weight(self, name: Any, weight: Any, knot: Any = ...) -> Any:
        """Sets a term's weight (every knot, or one)."""
    def weight(self, name: Any, knot: Any) -> Any:
        """A term's weight at a knot."""
    ...

class ReachPlanner:
    """A reaching planner for one model and scenario (reuse it across targets)."""
    def __init__(self, model: Any, pole: Any = ..., obstacle: Any = ..., self_collision: Any = ..., time_limit: Any = ..., simplify: Any = ..., pole_margin: Any = ..., seed: Any = ..., collision_backend: Any = ..., start: Any = ..., collision: Any = ...) -> None: ...
    def backend_check(self, x: Any) -> Any:
        """The collision test of the selected backend on a planning state (None: valid)."""
    base_reference: Any
    bounds: Any
    def capsules(self, q: Any) -> Any:
        """The capsules of configuration q: list of (name, link, a, b, radius) in the world frame."""
    def check(self, x: Any) -> Any:
        """The validity check of the planner on a planning state; returns None when valid, else
the reason ("limits", "com", "collision <a>/<b>")."""
    collision: Any
    def collision_pairs(self) -> Any:
        """Names of the self-collision pairs checked, and of the pole bodies."""
    def collision_report(self, q: Any) -> Any:
        """What the collision model says about each pair at configuration q, on the deciding
geometry: `{"pole": [(body, hit, distance)], "self": [(body, body, hit, distance)]}`."""
    com_box: Any
    def constraint_distance(self, x: Any) -> Any:
        """Sole residual |f(x)| (wb22)."""
    dim: Any
    def distances(self, q: Any) -> Any:
        """Pole clearance and smallest self distance of configuration q (on the deciding geometry)."""
    feet_reference: Any
    model: Any
    nu: Any
    nx: Any
    def plan(self, target: Any, task_id: Any = ...) -> Any:
        """Plans from the start (half_sitting unless given) to `target` (hand position in the half-sitting base frame).
Returns a dict: status, ok, xs (101 x nx), us (100 x nu), path, min_clearance, stats."""
    def pole_capsule(self) -> Any:
        """The pole capsule (a, b, radius) in the world frame, or None."""
    def quasi_static_torque(self, q: Any) -> Any:
        """Quasi-static torque of configuration q: (u, base residual)."""
    x_start: Any
    def x_to_q(self, x: Any) -> Any:
        """Pinocchio configuration of a planning state."""
    ...

class ResidualModelAbstract:
    """Base class of residual models."""
    kind: Any
    nr: Any
    reference: Any
    ...

class ResidualModelCapsulePair(ResidualModelAbstract):
    """`p1 - p2` between the closest points of two capsule axes (thesis (7.1)); use with
`ActivationModel2NormBarrier(3, d_min + r1 + r2)`."""
    def __init__(self, state: Any, capsule1: Any, capsule2: Any, nu: Any = ...) -> None: ...
    ...

class ResidualModelCoMPosition(ResidualModelAbstract):
    """Centre-of-mass position."""
    def __init__(self, state: Any, cref: Any, nu: Any = ...) -> None: ...
    ...

class ResidualModelCoMVelocity(ResidualModelAbstract):
    """Centre-of-mass velocity."""
    def __init__(self, state: Any, vref: Any, nu: Any = ...) -> None: ...
    ...

class ResidualModelContactCoPPosition(ResidualModelAbstract):
    """`A_cop lambda` (keep the local CoP in the sole)."""
    def __init__(self, state: Any, frame_id: Any, cop: Any, nu: Any = ...) -> None: ...
    ...

class ResidualModelContactCoPRatio(ResidualModelAbstract):
    """`(-tau_y, tau_x) / (W f_z)` of the 6D contact on a frame (thesis (5.5))."""
    def __init__(self, state: Any, frame_id: Any, half_width: Any = ..., fz_min: Any = ..., nu: Any = ...) -> None: ...
    ...

class ResidualModelContactForce(ResidualModelAbstract):
    """Contact force/wrench of the contact on a frame."""
    def __init__(self, state: Any, frame_id: Any, fref: Any, nc: Any, nu: Any = ...) -> None: ...
    ...

class ResidualModelContactWrenchCone(ResidualModelAbstract):
    """`A lambda` (or `A (lambda - lambda_ref)`) with a wrench cone."""
    def __init__(self, state: Any, frame_id: Any, cone: Any, nu: Any = ..., fref: Any = ...) -> None: ...
    ...

class ResidualModelControl(ResidualModelAbstract):
    """`u - u_ref`."""
    def __init__(self, state: Any, uref_or_nu: Any) -> None: ...
    ...

class ResidualModelControlGrav(ResidualModelAbstract):
    """`S^T u - g(q)`."""
    def __init__(self, state: Any, nu: Any = ...) -> None: ...
    ...

class ResidualModelFeetCollision(ResidualModelAbstract):
    """Distances between the toe, centre and heel points of two soles (thesis (6.3)); use with
`ActivationModelQuadraticBarrier` on `[d_m, inf)`."""
    def __init__(self, state: Any, left_frame: Any, right_frame: Any, half_length: Any = ..., nu: Any = ...) -> None: ...
    ...

class ResidualModelFootHeight(ResidualModelAbstract):
    """`z_frame - z_ref` (thesis (6.1))."""
    def __init__(self, state: Any, frame_id: Any, z_ref: Any = ..., nu: Any = ...) -> None: ...
    ...

class ResidualModelFramePlacement(ResidualModelAbstract):
    """Frame placement (SE3 log) towards a target."""
    def __init__(self, state: Any, frame_id: Any, pref: Any, nu: Any = ...) -> None: ...
    ...

class ResidualModelFrameRotation(ResidualModelAbstract):
    """Frame rotation (SO3 log) towards a target."""
    def __init__(self, state: Any, frame_id: Any, rref: Any, nu: Any = ...) -> None: ...
    ...

class ResidualModelFrameTranslation(ResidualModelAbstract):
    """Frame translation towards a target."""
    def __init__(self, state: Any, frame_id: Any, xref: Any, nu: Any = ...) -> None: ...
    ...

class ResidualModelFrameVelocity(ResidualModelAbstract):
    """Frame velocity in a reference frame."""
    def __init__(self, state: Any, frame_id: Any, vref: Any, reference: Any = ..., nu: Any = ...) -> None: ...
    ...

class ResidualModelHighFly(ResidualModelAbstract):
    """`v_xy exp(-gamma (z - z0))` (thesis (6.2))."""
    def __init__(self, state: Any, frame_id: Any, gamma: Any = ..., z0: Any = ..., nu: Any = ...) -> None: ...
    ...

class ResidualModelHighFlySigmoid(ResidualModelAbstract):
    """`v_xy exp(-gamma |z - z0 - s(x)|)` over the sigmoid `s` of thesis (6.8)-(6.12); reference
`[h, x_h, w]`."""
    def __init__(self, state: Any, frame_id: Any, h: Any, x_h: Any, w: Any = ..., gamma: Any = ..., direction: Any = ..., z0: Any = ..., nu: Any = ...) -> None: ...
    ...

class ResidualModelPointDistances(ResidualModelAbstract):
    """Distances between every point of a first set and every point of a second set (points given
as `(frame_id, local point)`)."""
    def __init__(self, state: Any, first: Any, second: Any, nu: Any = ...) -> None: ...
    ...

class ResidualModelState(ResidualModelAbstract):
    """`x (-) x_ref`."""
    def __init__(self, state: Any, xref: Any = ..., nu: Any = ...) -> None: ...
    ...

class RigidContact:
    """A rigid contact on a frame for [`contact_dynamics`]: `kind` is "6d" (placement fixed at the
4x4 `reference`) or "3d" (point fixed at the 3-vector `reference`); Baumgarte `gains`."""
    def __init__(self, frame_id: Any, kind: Any = ..., reference: Any = ..., gains: Any = ..., name: Any = ...) -> None: ...
    dim: Any
    frame_id: Any
    ...

class ShootingProblem:
    """A shooting problem. Several solvers may solve it (Crocoddyl's shared problem): each call of
a solver lends the problem to it for the call, so every solver sees its current `x0`, models
and references."""
    def __init__(self, x0: Any, running_models: Any, terminal_model: Any) -> None: ...
    T: Any
    def calc(self, xs: Any, us: Any) -> Any:
        """Total cost at `(xs, us)`."""
    def calc_diff(self, xs: Any, us: Any) -> Any:
        """Derivatives at `(xs, us)` (after calc)."""
    def circular_append(self, model: Any) -> Any:
        """Receding horizon: drop the first knot, append `model`."""
    def knot_cost(self, t: Any) -> Any:
        """Cost of knot `t` of the last calc (the terminal knot is `T`)."""
    ndx: Any
    nthreads: Any
    nx: Any
    def quasi_static(self, xs: Any) -> Any:
        """Quasi-static controls of the running knots at the states `xs` (`T` of them), each with
its knot's contacts (Crocoddyl's `quasiStatic`)."""
    def rollout(self, us: Any) -> Any:
        """States obtained by integrating `us` from `x0`."""
    def set_terminal_model(self, model: Any) -> Any:
        """Replaces the terminal model."""
    def update_model(self, t: Any, model: Any) -> Any:
        """Replaces the running model at knot `t`."""
    x0: Any
    ...

class SolverFDDP:
    """The FDDP solver. Its problem is shared: other solvers may solve it too, and a change made to
the problem (x0, a model, a reference) is seen by the next call of each."""
    def __init__(self, problem: Any) -> None: ...
    K: Any
    Qu: Any
    Vx: Any
    Vxx: Any
    alphas: Any
    def backward_pass(self) -> Any:
        """The Riccati backward pass."""
    def calc_diff(self) -> Any:
        """Derivatives at the candidate (first call also runs calc) and gaps."""
    cost: Any
    d: Any
    early_rejection: Any
    early_rejections: Any
    ffeas: Any
    def forward_pass(self, steplength: Any) -> Any:
        """The forward pass for a step length."""
    fs: Any
    is_feasible: Any
    iter: Any
    k: Any
    preg: Any
    problem: Any
    reg_max: Any
    reg_min: Any
    def riccati_gain(self) -> Any:
        """`du_0/dx_0 = -K_0`."""
    def set_callbacks(self, callbacks: Any) -> Any:
        """Python callables called after each iteration with a dict (iter, cost, stop, grad, preg,
step, ffeas, is_feasible)."""
    def set_candidate(self, xs: Any, us: Any, is_feasible: Any = ...) -> Any:
        """Sets the candidate iterate."""
    def solve(self, init_xs: Any = ..., init_us: Any = ..., maxiter: Any = ..., is_feasible: Any = ..., init_reg: Any = ...) -> Any:
        """Solves from a warm start; returns True on convergence."""
    def solve_one_iteration(self, init_xs: Any, init_us: Any) -> Any:
        """One FDDP iteration (MPC mode) from a warm start."""
    step_length: Any
    stop: Any
    def target_sensitivity(self, cost_name: Any) -> Any:
        """`du_0/dr*` of the named frame-translation cost (nu x 3), at the current iterate."""
    th_acceptstep: Any
    th_stop: Any
    us: Any
    verbose: Any
    xs: Any
    ...

class StateMultibody:
    """The multibody state space (`x = (q, v)`, `ndx = 2 nv`)."""
    def __init__(self, model: Any) -> None: ...
    def diff(self, x0: Any, x1: Any) -> Any:
        """`x1 (-) x0`."""
    def integrate(self, x: Any, dx: Any) -> Any:
        """`x (+) dx`."""
    model: Any
    ndx: Any
    nq: Any
    nv: Any
    nx: Any
    def zero(self) -> Any:
        """`(neutral, 0)`."""
    ...

class TaskIndex:
    """A K-D tree over task keys (`TaskIndex(thetas, ids=None, scaling=None)`)."""
    def __init__(self, thetas: Any, ids: Any = ..., scaling: Any = ...) -> None: ...
    def __len__(self, /) -> Any:
        """Return len(self)."""
    dim: Any
    def k_nearest(self, query: Any, k: Any) -> Any:
        """The `k` nearest `(id, distance)`, nearest first."""
    def nearest(self, query: Any) -> Any:
        """`(id, distance)` of the nearest key."""
    ...

class WrenchCone:
    """The linearised wrench cone of a rectangular sole."""
    def __init__(self, rot: Any, mu: Any, box_: Any, nf: Any = ..., inner_appr: Any = ..., min_nforce: Any = ..., max_nforce: Any = ...) -> None: ...
    A: Any
    lb: Any
    ub: Any
    ...

def aba(model: Any, data: Any, q: Any, v: Any, tau: Any, fext: Any = ...) -> Any:
    """Forward dynamics by the articulated-body algorithm."""

def accept_memory_proposal(solver: Any, proposal: Any, xs: Any = ..., us: Any = ...) -> Any:
    """Alg. 3, lines 15-23: compares the memory's proposal with the shifted current solution under
the current OCP and returns the warm start to take. `solver` is the MPC's `SolverFDDP`
(its problem's `x0` must already be the measured state; the current solution defaults to
`solver.xs` / `solver.us`), or a `ShootingProblem` (then pass `xs` and `us`). `proposal`:
a `MemoryServerResult`, a `MemoryResult` or a tuple `(xs, us)`."""

def bezier_swing(p0: Any, p1: Any, apex: Any, tau: Any) -> Any:
    """The minimum-jerk Bezier swing position at `tau` from `p0` to `p1` with an apex `apex` above
the chord."""

def build_library(model: Any, out: Any, n: Any = ..., seed: Any = ..., workers: Any = ..., pole: Any = ..., scenario: Any = ..., grid: Any = ..., box: Any = ..., time_limit: Any = ..., simplify: Any = ..., start: Any = ..., shard_dir: Any = ..., keep_shards: Any = ..., progress: Any = ..., max_attempts: Any = ..., pole_range: Any = ..., collision_threshold: Any = ..., optimize: Any = ..., optimize_max_iter: Any = ..., collision: Any = ...) -> Any:
    """`build_library(model, out, n=1000, seed=0, workers=None, pole=(0.6, 0.3), scenario="avoid",
grid=None, box=None, time_limit=None, simplify="rope", start=None, shard_dir=None,
keep_shards=False, progress=False, max_attempts=None, pole_range=None,
collision_threshold="axis", optimize=True, optimize_max_iter=500, collision="meshes")`: builds (or resumes)
a library of `n` successful trajectories (at most `max_attempts` targets drawn, default
3 n); returns the summary dict. `start`: the configuration q every path starts from
(default half_sitting). `pole_range`: `((xmin, xmax), (ymin, ymax))` or
`"XMIN:XMAX,YMIN:YMAX"`, each task drawing its pole axis there (task keys
`(target, pole x, pole y)`). `collision_threshold`: `"axis"` (the library OCP's collision
cost starts 0.15 m from the pole's axis) or `"surface"` (0.15 m of clearance).
`optimize`: each plan is also solved to convergence offline with the library's OCP (at most
`optimize_max_iter` FDDP iterations) and stored next to it (`xs_opt`, `us_opt`)."""

def capsule_distance(a1: Any, b1: Any, r1: Any, a2: Any, b2: Any, r2: Any) -> Any:
    """Signed distance between two capsules (segments a-b with radii), and the closest points."""

def center_of_mass(model: Any, data: Any, q: Any, v: Any = ..., a: Any = ...) -> Any:
    """Centre of mass (world); with `v` (and `a`) also fills `data.vcom` (and `data.acom`)."""

def cli_main(argv: Any) -> Any:
    """Entry point of the `memmo` console script: parses `argv` (program name first), runs the
command and returns the process exit code."""

def compute_aba_derivatives(model: Any, data: Any, q: Any, v: Any, tau: Any, fext: Any = ...) -> Any:
    """ABA derivatives: `(ddq_dq, ddq_dv, ddq_dtau)`."""

def compute_forward_kinematics_derivatives(model: Any, data: Any, q: Any, v: Any, a: Any) -> Any:
    """Kinematic derivatives at `(q, v, a)` (needed before the frame derivatives)."""

def compute_generalized_gravity(model: Any, data: Any, q: Any) -> Any:
    """Generalised gravity `g(q)`."""

def compute_joint_jacobians(model: Any, data: Any, q: Any) -> Any:
    """Every joint Jacobian in the world frame (6 x nv)."""

def compute_minverse(model: Any, data: Any, q: Any) -> Any:
    """Inverse of the joint-space inertia matrix."""

def compute_rnea_derivatives(model: Any, data: Any, q: Any, v: Any, a: Any, fext: Any = ...) -> Any:
    """RNEA derivatives: `(dtau_dq, dtau_dv, dtau_da)`."""

def compute_total_mass(model: Any) -> Any:
    """Total mass of the model."""

def contact_dynamics(model: Any, data: Any, q: Any, v: Any, tau: Any, contacts: Any, damping: Any = ...) -> Any:
    """Contact-constrained forward dynamics: `(ddq, lambda)` with `M ddq + b = tau + Jc^T lambda`."""

def contact_dynamics_derivatives(model: Any, data: Any, q: Any, v: Any, tau: Any, contacts: Any, damping: Any = ...) -> Any:
    """Contact dynamics derivatives: `(ddq_dq, ddq_dv, ddq_dtau, dlambda_dq, dlambda_dv, dlambda_dtau)`."""

def crba(model: Any, data: Any, q: Any) -> Any:
    """Joint-space inertia matrix (full, symmetric)."""

def d_difference(model: Any, q0: Any, q1: Any, arg: Any) -> Any:
    """Jacobian of `difference(q0, q1)` w.r.t. `q0` (arg 0) or `q1` (arg 1)."""

def d_integrate(model: Any, q: Any, v: Any, arg: Any) -> Any:
    """Jacobian of `integrate(q, v)` w.r.t. `q` (arg 0 / "q") or `v` (arg 1 / "v")."""

def difference(model: Any, q0: Any, q1: Any) -> Any:
    """`q1 (-) q0`."""

def forward_kinematics(model: Any, data: Any, q: Any, v: Any = ..., a: Any = ...) -> Any:
    """Forward kinematics with optional velocity and acceleration."""

def frame_acceleration(model: Any, data: Any, frame_id: Any, reference: Any = ...) -> Any:
    """Spatial acceleration of a frame."""

def frame_acceleration_derivatives(model: Any, data: Any, frame_id: Any, reference: Any = ...) -> Any:
    """Frame acceleration derivatives `(v_dq, a_dq, a_dv, a_da)` after the kinematic derivatives."""

def frame_classical_acceleration(model: Any, data: Any, frame_id: Any, reference: Any = ...) -> Any:
    """Classical acceleration of a frame."""

def frame_jacobian(model: Any, data: Any, q: Any, frame_id: Any, reference: Any = ...) -> Any:
    """Jacobian of a frame at `q` (6 x nv) in `reference` ("local", "world", "local_world_aligned")."""

def frame_placement(model: Any, data: Any, frame_id: Any) -> Any:
    """Placement of a frame in the world (4x4), from the last forward kinematics."""

def frame_velocity(model: Any, data: Any, frame_id: Any, reference: Any = ...) -> Any:
    """Spatial velocity of a frame `[linear; angular]`."""

def frame_velocity_derivatives(model: Any, data: Any, frame_id: Any, reference: Any = ...) -> Any:
    """Frame velocity derivatives `(v_dq, v_dv)` after the kinematic derivatives."""

def frames_forward_kinematics(model: Any, data: Any, q: Any) -> Any:
    """Forward kinematics and every frame placement."""

def integrate(model: Any, q: Any, v: Any) -> Any:
    """`q (+) v`."""

def jacobian_center_of_mass(model: Any, data: Any, q: Any) -> Any:
    """Jacobian of the centre of mass (3 x nv)."""

def joint_jacobian(model: Any, data: Any, q: Any, joint_id: Any, reference: Any = ...) -> Any:
    """Jacobian of a joint frame at `q` (6 x nv)."""

def library_worker(out_fd: Any) -> Any:
    """The worker loop (`python -m memmo.worker`): reads its configuration and then task lines on
stdin, writes one frame per task to the file descriptor `out_fd`. Returns the exit code."""

def load_model(preset: Any, urdf: Any = ..., srdf: Any = ...) -> Any:
    """Loads a preset (`talos-arm6`, `talos-wb22`, `talos-legs14`, `talos-full`), from the installed
example-robot-data or explicit `urdf` / `srdf` paths."""

def neutral(model: Any) -> Any:
    """Neutral configuration."""

def nonlinear_effects(model: Any, data: Any, q: Any, v: Any) -> Any:
    """Nonlinear effects `b(q, v)`."""

def normalize(model: Any, q: Any) -> Any:
    """Normalised copy of a configuration."""

def ocp_avoid(kwargs: Any = ...) -> Any:
    """`memmo.ocp.avoid(**kwargs)` (thesis Sec. 7.3); see `memmo/ocp.py`."""

def ocp_avoid_scenario(robot: Any = ...) -> Any:
    """`memmo.ocp.avoid_scenario(robot)`: the avoid OCP's parameters as a library stores them."""

def ocp_push(kwargs: Any = ...) -> Any:
    """`memmo.ocp.push(**kwargs)` (thesis Sec. 6.2.1); see `memmo/ocp.py`."""

def ocp_reach(kwargs: Any = ...) -> Any:
    """`memmo.ocp.reach(**kwargs)` (thesis Sec. 4.3); see `memmo/ocp.py`."""

def ocp_stairs(kwargs: Any = ...) -> Any:
    """`memmo.ocp.stairs(**kwargs)` (thesis Sec. 6.2.2); see `memmo/ocp.py`."""

def ocp_walk(kwargs: Any = ...) -> Any:
    """`memmo.ocp.walk(**kwargs)` (thesis Sec. 5.2); see `memmo/ocp.py`."""

def plan_reach(model: Any, target: Any, seed: Any = ..., task_id: Any = ..., pole: Any = ..., obstacle: Any = ..., self_collision: Any = ..., time_limit: Any = ..., simplify: Any = ..., pole_margin: Any = ..., start: Any = ..., collision: Any = ...) -> Any:
    """`plan_reach(model, target, seed=0, task_id=0, **options)`: one plan with a fresh planner."""

def random_configuration(model: Any, seed: Any = ...) -> Any:
    """Random configuration within the position limits (`seed` for reproducibility)."""

def rnea(model: Any, data: Any, q: Any, v: Any, a: Any, fext: Any = ...) -> Any:
    """Inverse dynamics (optionally with external forces, one 6-vector per joint in the joint frame)."""

def robot_data_dir() -> Any:
    """The folder of example-robot-data's robots, as memmo finds it."""

def run_grid(library: Any, out: Any, pole: Any = ..., x: Any = ..., y: Any = ..., z: Any = ..., max_iter: Any = ..., reach_tol: Any = ..., k: Any = ..., threads: Any = ..., plot: Any = ..., progress: Any = ..., pole_weight: Any = ..., trajectory: Any = ...) -> Any:
    """`run_grid(library, out, pole=None, x="0.65", y="0.1:0.5:21", z="-0.2:0.2:21", max_iter=100,
reach_tol=0.05, k=1, threads=None, plot=True, progress=False, pole_weight=None,
trajectory="optimized")`: the convergence grid of thesis Fig. 7.3; returns the summary dict
(also written to `out/summary.json`). `trajectory`: the memory's stored trajectory,
`"optimized"` (where the library has one) or `"planned"`."""

def run_mpc(scenario: Any, out: Any, model: Any = ..., feedback: Any = ..., pd_gains: Any = ..., latency: Any = ..., duration: Any = ..., iters: Any = ..., threads: Any = ..., mpc_period: Any = ..., target: Any = ..., target_motion: Any = ..., pole: Any = ..., collision_threshold: Any = ..., period: Any = ..., push: Any = ..., release: Any = ..., memory: Any = ..., memory_server: Any = ..., memory_period: Any = ..., memory_latency: Any = ..., memory_k: Any = ..., refine_iters: Any = ..., plant_dt: Any = ..., plot: Any = ..., progress: Any = ..., skip_existing: Any = ...) -> Any:
    """`run_mpc(scenario, model=None, feedback="riccati", latency="measured", duration=None, out,
...)`: a closed-loop experiment (the keywords of `memmo mpc`); returns the summary dict. A run
that stops early (a diverged simulation) raises `RuntimeError` after writing its files."""

def run_walk(out: Any, gait: Any = ..., steps: Any = ..., trajectory_free: Any = ..., com_goal: Any = ..., stairs: Any = ..., first_step_height: Any = ..., step_depth: Any = ..., high_fly: Any = ..., sigmoid_x_offset: Any = ..., memory: Any = ..., step_length: Any = ..., step_height: Any = ..., model: Any = ..., feedback: Any = ..., latency: Any = ..., duration: Any = ..., iters: Any = ..., threads: Any = ..., contact_gains: Any = ..., push: Any = ..., plant_dt: Any = ..., plot: Any = ..., progress: Any = ..., skip_existing: Any = ...) -> Any:
    """`run_walk(out, gait="1", steps=6, model="talos-legs14", ...)`: a walking run in closed loop
(the keywords of `memmo walk`); returns the summary dict. A run that stops early raises
`RuntimeError` after writing its files."""

def sigmoid_height(x: Any, h: Any, x_h: Any, w: Any) -> Any:
    """The sigmoid height map of thesis (6.8): `(s(x), s'(x))`."""

def update_frame_placements(model: Any, data: Any) -> Any:
    """Updates every frame placement after forward kinematics."""

__version__: str
