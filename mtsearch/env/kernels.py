"""Batched numba kernels of the search model (paper §3, SPEC §1 steps 1-8).

State lives in arrays with a leading batch axis B; env b reads its parameter row
params[pidx[b]] (one row per distinct config: a population of configs steps in one call, and
a batch of one config reads one row that stays in cache) and draws from its RNG stream rng[b].
Random draws per step, in this order, for each env: for each target j unfound at the start
of the step, for each agent i within R_v of it, one uniform (detection); then for each agent
with no such target within R_v, one uniform (false alarm). Reset: the layout draws of generator.py.

Besides the public state, each env keeps its live list: the indices of its unfound targets in
increasing order (live[b, :n_live[b]]) and their coordinates (live_xy[b, 0] x, live_xy[b, 1] y),
so a step touches only unfound targets, in the order the draws need.

Agent state is laid out with the batch innermost: agents[plane, i, b] with the planes A_X, A_Y
(position), A_PHI (heading), A_COS, A_SIN (its cos and sin), A_CONTACT (1.0 while the agent is
in contact with the boundary, kept by the rule "once" of SPEC §2.1 S6), so the move loop runs
unit-stride across envs and vectorizes; the per-env constants it reads are gathered once into
envp[E_*, b] for the same reason. The public agent_pos [B, N, 2] and heading [B, N] are views
into it, and the contact flags [B, N] are read from it.

The arrays travel as the records of types.py: EnvTables (what the configs fix), EnvState,
Scratch and StepOut (a step's outputs); the kernels Python calls take one EnvRecord, the
handle on the first three.
"""

from __future__ import annotations

import math

from numba import njit, prange, uint64

from mtsearch.env.generator import episode_targets
from mtsearch.env.motion import DRIFT, EVASIVE, bounce_out, drift, drift_velocities, walk
from mtsearch.env.obstacles import inside, keep_out, place_episode
from mtsearch.env.types import EnvState, EnvTables, Scratch, StepOut
from mtsearch.rng import uniform

# Columns of the per-env parameter matrix params[B, N_PARAMS].
P_WIDTH = 0
P_HEIGHT = 1
P_DET_R2 = 2  # R_v²
P_SAFE = 3  # R_s
P_AVOID = 4  # D_a
P_AVOID_FACTOR = 5  # f_a
P_SPEED = 6  # V_R
P_PD = 7
P_PF = 8
P_R1 = 9
P_R2 = 10
P_RP = 11
P_RM = 12
P_ALPHA = 13
P_BETA = 14
P_REFX = 15  # R̄ / ‖R̄‖
P_REFY = 16
P_RHO = 17
P_ODOR_NORM = 18  # max |odor value|, so odor / norm lies in [-1, 1]
P_MIX = 19
P_JITTER = 20
P_HEADING0 = 21
P_DETER = 22
P_MODE = 23
P_EDGE2 = 24  # 4 squared odor-ring edges, columns 24..27
# Reciprocals and products the kernels need every step, computed once (same IEEE values).
P_INV_W = 28  # 1 / m
P_INV_H = 29  # 1 / n
P_INV_ODOR = 30  # 1 / P_ODOR_NORM
P_GAIN = 31  # R_s·f_a·V_R of Eq. 3
P_BETA_PI = 32  # β / π of Eq. 6
P_SAFE2 = 33  # R_s²
P_AVOID2 = 34  # D_a²
# The boundary rule (EnvConfig.boundary, SPEC §2.1 S6) as two 0/1 flags; both 0 is "clip".
P_ONCE = 35
P_REFLECT = 36
# The odor of each of the RING_SETS ring bit sets of _scan (bit 5 masked off), columns 37..68.
P_ODOR_TABLE = 37
RING_SETS = 32
# SPEC §7 (beyond the paper), after the table so that the columns above keep their places.
P_MOTION = P_ODOR_TABLE + RING_SETS  # target motion code (motion.MOTION_CODES)
P_VMAX = P_MOTION + 1  # v_max
P_SIGMA = P_MOTION + 2  # σ_a
P_EVADE_R2 = P_MOTION + 3  # R_e²
P_VE = P_MOTION + 4  # v_e
P_CUR_X = P_MOTION + 5  # the current c of drift
P_CUR_Y = P_MOTION + 6
P_SPREAD = P_MOTION + 7
P_SCALE_LO = P_MOTION + 8
P_SCALE_HI = P_MOTION + 9
P_OBST_R = P_MOTION + 10  # R_O
P_OBST_R2 = P_MOTION + 11  # R_O²
P_GAP = P_MOTION + 12  # least edge-to-edge distance of two obstacles
P_CLEAR = P_MOTION + 13  # R_O + D_a: least distance of a centre from a start
P_INV_RV = P_MOTION + 14  # 1 / R_v of the obstacle sensor
N_PARAMS = P_MOTION + 15

# Planes of the agent state agents[N_PLANES, N, B].
A_X = 0
A_Y = 1
A_PHI = 2
A_COS = 3
A_SIN = 4
A_CONTACT = 5
N_PLANES = 6

# Rows of the per-env constants envp[N_ENV_ROWS, B]: envp[r, b] = params[pidx[b], ENV_COLUMNS[r]].
E_WIDTH = 0
E_HEIGHT = 1
E_SPEED = 2
E_INV_W = 3
E_INV_H = 4
E_INV_ODOR = 5
E_ONCE = 6
E_REFLECT = 7
E_OBST_R = 8  # SPEC §7's obstacle rows, for its batch-wide passes
E_OBST_R2 = 9
E_INV_RV = 10
ENV_COLUMNS = (
    P_WIDTH,
    P_HEIGHT,
    P_SPEED,
    P_INV_W,
    P_INV_H,
    P_INV_ODOR,
    P_ONCE,
    P_REFLECT,
    P_OBST_R,
    P_OBST_R2,
    P_INV_RV,
)
N_ENV_ROWS = len(ENV_COLUMNS)

# Rows of the move loop's per-env results moved[N_MOVED, B].
M_PAID = 0  # moves that pay r_p
M_CLOSEST2 = 1
M_INSIDE = 2  # SPEC §7: 1.0 while the agent at hand ended inside an obstacle
M_BLOCKED = 3  # SPEC §7: moves into an obstacle undone
N_MOVED = 4

# Live lists are padded to a multiple of this many slots with copies of their last target, so
# the vectorized scan loop runs even for a handful of targets; one vector of four doubles, as
# most envs have few live targets left (8 measured ~2 % slower at B = 1024).
LIVE_BLOCK = 4

# Columns of the reward components [B, N_COMPONENTS], in summation order.
COMPONENTS = ("movement", "odor", "find", "all_found", "boundary", "collision", "presence")
N_COMPONENTS = len(COMPONENTS)


def observation_dim(n_agents: int, n_obstacles: int = 0) -> int:
    """Per-agent observation length: pose 4, others 2(N-1), sensor, odor, found, time; with
    obstacles the sensor of SPEC §7 (distance, bearing cos and sin) after them."""
    return 2 * n_agents + 6 + (3 if n_obstacles > 0 else 0)


def state_dim(n_agents: int, n_targets: int, n_obstacles: int = 0) -> int:
    """Global state length: every agent's pose, every target's (x, y, found), time, then
    every obstacle's (x, y, radius) (SPEC §7)."""
    return 4 * n_agents + 3 * n_targets + 1 + 3 * n_obstacles


@njit(cache=True, error_model="numpy", inline="always")
def _scan(b, p, params, state):
    """Where the live targets of env b lie for each agent, as bit sets rings[b, i].

    Bit r (r = 0..4) is set when a live target is at ring index r of Eq. 5 (0: within the
    innermost edge, 1-3: the three rings, 4: past the outer edge), bit 5 when one is within
    R_v. Branch-free, so the loop over targets vectorizes: most targets are far from every
    agent and then cost no branch. Padding slots repeat a live target: no bit changes.
    """
    agents, live_xy, rings = state.agents, state.live_xy, state.rings
    n_agents = agents.shape[1]
    n = live_padded(state.n_live[b])
    edge0 = params[p, P_EDGE2]
    edge1 = params[p, P_EDGE2 + 1]
    edge2 = params[p, P_EDGE2 + 2]
    edge3 = params[p, P_EDGE2 + 3]
    det_r2 = params[p, P_DET_R2]
    for i in range(n_agents):
        xi = agents[A_X, i, b]
        yi = agents[A_Y, i, b]
        bits = 0
        for k in range(n):
            dx = live_xy[b, 0, k] - xi
            dy = live_xy[b, 1, k] - yi
            d2 = dx * dx + dy * dy
            ring = int(d2 > edge0) + int(d2 > edge1) + int(d2 > edge2) + int(d2 > edge3)
            inside = int(d2 <= det_r2)
            bits |= (1 << ring) | (inside << 5)
        rings[b, i] = bits


@njit(cache=True, error_model="numpy", inline="always")
def _odor(b, p, params, state):
    """Each agent's odor from its ring bits (SPEC §1 step 6), looked up in the config's table
    (param_row: the max ring value over live targets, 0 if none); returns the sum over agents.
    A lookup, as the bits vary from agent to agent and step to step: selecting the max among
    the rings present costs a chain of dependent compares per agent."""
    rings, odor = state.rings, state.odor
    total = 0.0
    for i in range(rings.shape[1]):
        smelled = params[p, P_ODOR_TABLE + (rings[b, i] & (RING_SETS - 1))]
        odor[b, i] = smelled
        total += smelled
    return total


@njit(cache=True, error_model="numpy", inline="always")
def live_padded(n):
    """Slots the scan covers for n live targets: n rounded up to LIVE_BLOCK."""
    return (n + LIVE_BLOCK - 1) // LIVE_BLOCK * LIVE_BLOCK


@njit(cache=True, error_model="numpy", inline="always")
def _pad(b, live_xy, n):
    """Fill the padding slots of env b's live list with its last live target."""
    if n > 0:
        for k in range(n, live_padded(n)):
            live_xy[b, 0, k] = live_xy[b, 0, n - 1]
            live_xy[b, 1, k] = live_xy[b, 1, n - 1]


@njit(cache=True, error_model="numpy", inline="always")
def _relist(b, state):
    """Rebuild the live list of env b from its found flags."""
    target_pos, found, live, live_xy = state.target_pos, state.found, state.live, state.live_xy
    n = 0
    for j in range(found.shape[1]):
        if not found[b, j]:
            live[b, n] = j
            live_xy[b, 0, n] = target_pos[b, j, 0]
            live_xy[b, 1, n] = target_pos[b, j, 1]
            n += 1
    state.n_live[b] = n
    _pad(b, live_xy, n)


@njit(cache=True, error_model="numpy")
def actions_valid(actions, n_actions):
    """True when every action of the C-contiguous actions is in [0, n_actions)."""
    flat = actions.reshape(-1)
    bad = 0
    for k in range(flat.size):
        bad |= int(flat[k] < 0) | int(flat[k] >= n_actions)  # branch-free: it vectorizes
    return bad == 0


@njit(cache=True, error_model="numpy")
def wrap_angle(phi):
    """Heading into [-π, π)."""
    return phi - 2.0 * math.pi * math.floor((phi + math.pi) / (2.0 * math.pi))


@njit(cache=True, error_model="numpy", inline="always")
def turn(phi, dphi):
    """wrap_angle(phi + dphi) for phi in [-π, π) and |dphi| <= π (EnvConfig checks θ_max <= π),
    bit for bit, without the division and floor: there the floor is -1, 0 or 1, and it is 1
    exactly when phi + π >= 2π and -1 exactly when phi + π < 0 (rounding cannot cross either,
    as the doubles next to 2π are farther apart than 2π·2⁻⁵⁴)."""
    phi = phi + dphi
    s = phi + math.pi
    k = (1.0 if s >= 2.0 * math.pi else 0.0) - (1.0 if s < 0.0 else 0.0)
    return phi - 2.0 * math.pi * k


@njit(cache=True, error_model="numpy", inline="always")
def reflect(phi, flip_x, flip_y):
    """Heading phi in [-π, π) reflected at a vertical edge (flip_x: cos φ flips, φ -> π - φ)
    and/or a horizontal one (flip_y: sin φ flips, φ -> -φ), back in [-π, π) for turn()."""
    a = -phi if flip_y else phi
    a = math.pi - a if flip_x else a
    return a - 2.0 * math.pi if a >= math.pi else a


@njit(cache=True, error_model="numpy")
def reset_kernel(env, mask):
    """Start a new episode in every env b with mask[b]; the others are left untouched."""
    tables, s = env.tables, env.state
    params = tables.params
    agents = s.agents
    n_agents, n_batch = agents.shape[1], agents.shape[2]
    n_targets = s.found.shape[1]
    for b in range(n_batch):
        p = tables.pidx[b]
        if not mask[b]:
            continue
        h0 = params[p, P_HEADING0]
        for i in range(n_agents):
            agents[A_X, i, b] = tables.start[b, i, 0]
            agents[A_Y, i, b] = tables.start[b, i, 1]
            agents[A_PHI, i, b] = h0
            agents[A_COS, i, b] = math.cos(h0)
            agents[A_SIN, i, b] = math.sin(h0)
            agents[A_CONTACT, i, b] = 0.0
            s.sensor[b, i] = 0.0
        width, height = params[p, P_WIDTH], params[p, P_HEIGHT]
        radius = params[p, P_OBST_R]
        if tables.obstacles:
            # SPEC §7: the obstacles first, from the episode's stream, then targets outside them.
            gap, clear = params[p, P_GAP], params[p, P_CLEAR]
            place_episode(
                s.rng[b], width, height, radius, gap, tables.start[b], clear, s.obstacles[b]
            )
        drew_uniform = episode_targets(
            s.rng[b],
            int(params[p, P_MODE]),
            params[p, P_DETER] != 0.0,
            params[p, P_JITTER],
            params[p, P_MIX],
            width,
            height,
            tables.base[b],
            s.target_pos[b],
        )
        if tables.obstacles:
            _obstacle_planes(b, s)
            keep_out(s.rng[b], drew_uniform, s.obstacles, b, radius, width, height, s.target_pos[b])
        if tables.motion:
            s.target_vel[b] = 0.0  # SPEC §7: walks start at rest
            if int(params[p, P_MOTION]) == DRIFT:
                cur_x, cur_y = params[p, P_CUR_X], params[p, P_CUR_Y]
                lo, hi = params[p, P_SCALE_LO], params[p, P_SCALE_HI]
                drift_velocities(
                    s.rng[b], cur_x, cur_y, params[p, P_SPREAD], lo, hi, s.target_vel[b]
                )
        s.contacts[b] = 0
        for j in range(n_targets):
            s.found[b, j] = False
            s.found_step[b, j] = -1
        s.t[b] = 0
        s.done[b] = False
        s.terminated[b] = False
        s.truncated[b] = False
        _relist(b, s)
        _scan(b, p, params, s)
        _odor(b, p, params, s)


@njit(cache=True, error_model="numpy", inline="always")
def _obstacle_planes(b, state):
    """Env b's obstacle centres into obstacle_xy, batch innermost for the passes over envs."""
    for q in range(state.obstacles.shape[1]):
        state.obstacle_xy[0, q, b] = state.obstacles[b, q, 0]
        state.obstacle_xy[1, q, b] = state.obstacles[b, q, 1]


@njit(cache=True, error_model="numpy")
def refresh_kernel(env):
    """Headings' cos/sin, live lists and odor of all envs from the state (after set_state)."""
    tables, s = env.tables, env.state
    agents = s.agents
    n_agents, n_batch = agents.shape[1], agents.shape[2]
    for b in range(n_batch):
        p = tables.pidx[b]
        for i in range(n_agents):
            agents[A_COS, i, b] = math.cos(agents[A_PHI, i, b])
            agents[A_SIN, i, b] = math.sin(agents[A_PHI, i, b])
        _obstacle_planes(b, s)
        _relist(b, s)
        _scan(b, p, tables.params, s)
        _odor(b, p, tables.params, s)


# Not inlined into step_kernel: on its own the pass keeps its pointers in registers.
@njit(cache=True, error_model="numpy")
def observe_kernel(tables, state, obs, sensor_out, odor_out):
    """Observations [B, N, D] of all envs (SPEC §1 layout), a function of the state alone, and
    copies of sensor and odor into sensor_out and odor_out (one load each for both: the stores
    may alias them for the compiler, so a second loop would load again; observe_into passes
    sensor and odor themselves)."""
    envp, t_max = tables.envp, tables.t_max
    agents, n_live, t, sensor, odor = state.agents, state.n_live, state.t, state.sensor, state.odor
    n_agents = agents.shape[1]
    n_targets = state.found.shape[1]
    # Unsigned column offsets: a signed one costs a negative-index check on every store.
    tail = uint64(2 * n_agents + 2)  # sensor, odor, found fraction, time
    for b in range(obs.shape[0]):
        inv_w = envp[E_INV_W, b]
        inv_h = envp[E_INV_H, b]
        inv_odor = envp[E_INV_ODOR, b]
        frac = (n_targets - n_live[b]) / n_targets
        tt = t[b] / t_max
        for i in range(n_agents):
            xi = agents[A_X, i, b]
            yi = agents[A_Y, i, b]
            obs[b, i, 0] = xi * inv_w
            obs[b, i, 1] = yi * inv_h
            obs[b, i, 2] = agents[A_COS, i, b]
            obs[b, i, 3] = agents[A_SIN, i, b]
            k = uint64(4)
            for j in range(n_agents):
                if j != i:
                    obs[b, i, k] = (agents[A_X, j, b] - xi) * inv_w
                    obs[b, i, k + uint64(1)] = (agents[A_Y, j, b] - yi) * inv_h
                    k += uint64(2)
            sensed = sensor[b, i]
            smelled = odor[b, i]
            obs[b, i, tail] = sensed
            obs[b, i, tail + uint64(1)] = smelled * inv_odor
            obs[b, i, tail + uint64(2)] = frac
            obs[b, i, tail + uint64(3)] = tt
            sensor_out[b, i] = sensed
            odor_out[b, i] = smelled


@njit(cache=True, error_model="numpy")
def observe_obstacles(tables, state, scratch, obs):
    """The obstacle sensor of SPEC §7 into the last 3 columns of every agent's observation:
    distance from the agent to the nearest obstacle's surface over R_v, clipped to [0, 1],
    and the bearing to its centre relative to the heading as (cos, sin). Envs innermost, so
    the search for the nearest vectorizes; the first of equally near obstacles counts."""
    envp, agents, centres = tables.envp, state.agents, state.obstacle_xy
    near = scratch.nearest
    col = obs.shape[2] - 3
    n_batch = agents.shape[2]
    for i in range(agents.shape[1]):
        for b in range(n_batch):
            near[0, b] = math.inf
            near[1, b] = 0.0
            near[2, b] = 0.0
        for q in range(centres.shape[1]):
            for b in range(n_batch):
                dx = centres[0, q, b] - agents[A_X, i, b]
                dy = centres[1, q, b] - agents[A_Y, i, b]
                d2 = dx * dx + dy * dy
                closer = d2 < near[0, b]
                near[0, b] = d2 if closer else near[0, b]
                near[1, b] = dx if closer else near[1, b]
                near[2, b] = dy if closer else near[2, b]
        for b in range(n_batch):
            d = math.sqrt(near[0, b])
            c, s = agents[A_COS, i, b], agents[A_SIN, i, b]
            bx, by = near[1, b], near[2, b]
            obs[b, i, col] = min(max((d - envp[E_OBST_R, b]) * envp[E_INV_RV, b], 0.0), 1.0)
            obs[b, i, col + 1] = (bx * c + by * s) / d if d != 0.0 else 1.0
            obs[b, i, col + 2] = (by * c - bx * s) / d if d != 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def observe_into(env, obs):
    """observe_kernel from Python: the current observations of every env into obs."""
    s = env.state
    observe_kernel(env.tables, s, obs, s.sensor, s.odor)
    if env.tables.obstacles:
        observe_obstacles(env.tables, s, env.scratch, obs)


@njit(cache=True, error_model="numpy", inline="always")
def _closest(agents, moved):
    """moved[M_CLOSEST2, b] = the smallest squared distance of a pair of agents in env b."""
    n_agents, n_batch = agents.shape[1], agents.shape[2]
    for b in range(n_batch):
        moved[M_CLOSEST2, b] = math.inf
    for i in range(n_agents):
        for j in range(i + 1, n_agents):
            for b in range(n_batch):
                dx = agents[A_X, i, b] - agents[A_X, j, b]
                dy = agents[A_Y, i, b] - agents[A_Y, j, b]
                d2 = dx * dx + dy * dy
                moved[M_CLOSEST2, b] = min(moved[M_CLOSEST2, b], d2)


@njit(cache=True, error_model="numpy")
def _closest_pair(b, agents):
    """The smallest squared distance of a pair of agents in env b alone."""
    closest = math.inf
    for i in range(agents.shape[1]):
        for j in range(i + 1, agents.shape[1]):
            dx = agents[A_X, i, b] - agents[A_X, j, b]
            dy = agents[A_Y, i, b] - agents[A_Y, j, b]
            closest = min(closest, dx * dx + dy * dy)
    return closest


# Not inlined: compiled inside step_kernel the loop does not vectorize (LLVM then sees it
# among too many other accesses to version it for aliasing).
@njit(cache=True, error_model="numpy")
def _move(done, envp, yawed, agents, moved):
    """Steps 1-2 of every env at once under the boundary rule "clip": turn, move, clip to the
    area (Eq. 1-2); moved[M_PAID, b] = how many moves were clipped; then _closest. Envs
    innermost and branch-free, so the loop vectorizes: a done env's lanes are computed too and
    then keep their old values."""
    n_agents, n_batch = agents.shape[1], agents.shape[2]
    for b in range(n_batch):
        moved[M_PAID, b] = 0.0
    for i in range(n_agents):
        for b in range(n_batch):
            on = not done[b]
            phi = turn(agents[A_PHI, i, b], yawed[0, i, b])  # Eq. 2
            # cos/sin of φ + Δφ by the angle-sum rule: two trig calls per agent would cost ~40 %
            # of the whole step; the rounding drift stays below 1e-13 over an episode.
            c0 = agents[A_COS, i, b]
            s0 = agents[A_SIN, i, b]
            c = c0 * yawed[1, i, b] - s0 * yawed[2, i, b]
            s = s0 * yawed[1, i, b] + c0 * yawed[2, i, b]
            x0 = agents[A_X, i, b]
            y0 = agents[A_Y, i, b]
            x = x0 + envp[E_SPEED, b] * c  # Eq. 2
            y = y0 + envp[E_SPEED, b] * s
            width = envp[E_WIDTH, b]
            height = envp[E_HEIGHT, b]
            out = int(x < 0.0) | int(x > width) | int(y < 0.0) | int(y > height)
            moved[M_PAID, b] += float(out) if on else 0.0
            agents[A_PHI, i, b] = phi if on else agents[A_PHI, i, b]
            agents[A_COS, i, b] = c if on else c0
            agents[A_SIN, i, b] = s if on else s0
            # The clip leaves an inside point unchanged.
            agents[A_X, i, b] = min(max(x, 0.0), width) if on else x0
            agents[A_Y, i, b] = min(max(y, 0.0), height) if on else y0
    _closest(agents, moved)


# A loop of its own: the rules' work inside _move's loop made a batch of "clip" envs pay for
# it (that loop measured ~1.7x slower at B = 1024), and a branch on the rule stops it vectorizing.
@njit(cache=True, error_model="numpy")
def _move_rules(done, envp, yawed, agents, moved):
    """_move under each env's boundary rule of SPEC §2.1 S6 (envp rows E_ONCE, E_REFLECT; both
    0 is "clip"). "once": r_p when a contact starts; "reflect": as "clip", and the heading's
    component normal to the edge hit flips."""
    n_agents, n_batch = agents.shape[1], agents.shape[2]
    for b in range(n_batch):
        moved[M_PAID, b] = 0.0
    for i in range(n_agents):
        for b in range(n_batch):
            on = not done[b]
            phi = turn(agents[A_PHI, i, b], yawed[0, i, b])  # Eq. 2
            c0 = agents[A_COS, i, b]
            s0 = agents[A_SIN, i, b]
            c = c0 * yawed[1, i, b] - s0 * yawed[2, i, b]
            s = s0 * yawed[1, i, b] + c0 * yawed[2, i, b]
            x0 = agents[A_X, i, b]
            y0 = agents[A_Y, i, b]
            x = x0 + envp[E_SPEED, b] * c  # Eq. 2
            y = y0 + envp[E_SPEED, b] * s
            width = envp[E_WIDTH, b]
            height = envp[E_HEIGHT, b]
            out_x = int(x < 0.0) | int(x > width)
            out_y = int(y < 0.0) | int(y > height)
            # "reflect": the heading's component normal to the edge hit flips.
            flip_x = int(envp[E_REFLECT, b] != 0.0) & out_x
            flip_y = int(envp[E_REFLECT, b] != 0.0) & out_y
            phi = reflect(phi, flip_x, flip_y) if flip_x | flip_y else phi
            c = -c if flip_x else c
            s = -s if flip_y else s
            agents[A_PHI, i, b] = phi if on else agents[A_PHI, i, b]
            agents[A_COS, i, b] = c if on else c0
            agents[A_SIN, i, b] = s if on else s0
            x = min(max(x, 0.0), width)
            y = min(max(y, 0.0), height)
            agents[A_X, i, b] = x if on else x0
            agents[A_Y, i, b] = y if on else y0
            # In contact ("once" keeps the flag): the move ends on the edge, clipped or not; the
            # avoidance push of step 4 is not a move and does not count. "once" pays when a
            # contact starts, the other rules for every clipped move.
            edge = int(x == 0.0) | int(x == width) | int(y == 0.0) | int(y == height)
            once = int(envp[E_ONCE, b] != 0.0)
            was = int(agents[A_CONTACT, i, b] != 0.0)
            paid = (edge & ~was) if once else (out_x | out_y)
            moved[M_PAID, b] += float(paid) if on else 0.0
            agents[A_CONTACT, i, b] = float(edge) if on and once else agents[A_CONTACT, i, b]
    _closest(agents, moved)


@njit(cache=True, error_model="numpy", inline="always")
def _unblock(b, p, params, state, prev):
    """SPEC §7: every agent of env b that ended inside an obstacle gets back its position (and
    boundary contact) from before the step; its heading keeps the step's turn, as at the
    boundary (SPEC §1 step 2), so it can turn away. Returns how many did."""
    agents, obstacles = state.agents, state.obstacles
    radius2 = params[p, P_OBST_R2]
    n = 0
    for i in range(agents.shape[1]):
        if inside(agents[A_X, i, b], agents[A_Y, i, b], obstacles, b, radius2) >= 0:
            agents[A_X, i, b] = prev[A_X, i, b]
            agents[A_Y, i, b] = prev[A_Y, i, b]
            agents[A_CONTACT, i, b] = prev[A_CONTACT, i, b]
            n += 1
    return n


# Not inlined: step_kernel's main loop calls it only after a push, and stays leaner without it.
@njit(cache=True, error_model="numpy")
def _block(b, p, params, state, prev):
    """_unblock of env b."""
    return _unblock(b, p, params, state, prev)


@njit(cache=True, error_model="numpy")
def _block_all(tables, state, scratch):
    """_unblock of every env not done, after the move, envs innermost so that the tests
    vectorize: a blocked move is not made and costs r_o = r_p (moved[M_PAID]; a clipped move
    ends on the edge, outside every obstacle: it never pays twice), and counts as an
    obstacle contact."""
    envp, agents, centres, prev, moved = (
        tables.envp,
        state.agents,
        state.obstacle_xy,
        scratch.prev,
        scratch.moved,
    )
    done, contacts = state.done, state.contacts
    n_batch = agents.shape[2]
    for b in range(n_batch):
        moved[M_BLOCKED, b] = 0.0
    for i in range(agents.shape[1]):
        for b in range(n_batch):
            moved[M_INSIDE, b] = 0.0
        for q in range(centres.shape[1]):
            for b in range(n_batch):
                dx = agents[A_X, i, b] - centres[0, q, b]
                dy = agents[A_Y, i, b] - centres[1, q, b]
                hit = dx * dx + dy * dy < envp[E_OBST_R2, b]
                moved[M_INSIDE, b] = 1.0 if hit else moved[M_INSIDE, b]
        for b in range(n_batch):
            undo = moved[M_INSIDE, b] != 0.0 and not done[b]
            agents[A_X, i, b] = prev[A_X, i, b] if undo else agents[A_X, i, b]
            agents[A_Y, i, b] = prev[A_Y, i, b] if undo else agents[A_Y, i, b]
            agents[A_CONTACT, i, b] = prev[A_CONTACT, i, b] if undo else agents[A_CONTACT, i, b]
            moved[M_BLOCKED, b] += 1.0 if undo else 0.0
    for b in range(n_batch):
        blocked = moved[M_BLOCKED, b]
        if blocked != 0.0:
            contacts[b] += int(blocked)
            moved[M_PAID, b] += blocked
            moved[M_CLOSEST2, b] = _closest_pair(b, agents)  # _move's is of the moves


@njit(cache=True, error_model="numpy")
def _move_live(tables, state):
    """SPEC §7: the live targets of every env not done move (motion.py), after the agents'
    move and before steps 3-6."""
    params, pidx = tables.params, tables.pidx
    s = state
    live, live_xy, vel = s.live, s.live_xy, s.target_vel
    ax, ay = s.agents[A_X], s.agents[A_Y]
    for b in range(s.done.shape[0]):
        p = pidx[b]
        mode = int(params[p, P_MOTION])
        if s.done[b] or mode == 0:
            continue
        n = s.n_live[b]
        width, height = params[p, P_WIDTH], params[p, P_HEIGHT]
        if mode == DRIFT:
            drift(b, n, width, height, live, live_xy, vel)
        else:
            motion = (params[p, P_VMAX], params[p, P_SIGMA], params[p, P_EVADE_R2], params[p, P_VE])
            walk(b, n, mode == EVASIVE, s.rng, motion, width, height, ax, ay, live, live_xy, vel)
        if tables.obstacles:
            bounce_out(b, n, s.obstacles, params[p, P_OBST_R], width, height, live, live_xy, vel)
        for k in range(n):
            j = live[b, k]
            s.target_pos[b, j, 0] = live_xy[b, 0, k]
            s.target_pos[b, j, 1] = live_xy[b, 1, k]
        _pad(b, live_xy, n)


# Not inlined: rarely run, and kept out of step_kernel's main loop it leaves that loop leaner.
@njit(cache=True, error_model="numpy")
def _avoid(b, p, params, envp, agents, push):
    """Steps 3-4 of env b: the collision penalty of pairs closer than R_s (Eq. 6) and the
    avoidance push of pairs closer than D_a (Eq. 3-4); returns the penalty."""
    n_agents = agents.shape[1]
    width = envp[E_WIDTH, b]
    height = envp[E_HEIGHT, b]
    safe2 = params[p, P_SAFE2]
    avoid2 = params[p, P_AVOID2]
    gain = params[p, P_GAIN]  # Eq. 3
    alpha = params[p, P_ALPHA]
    beta_pi = params[p, P_BETA_PI]
    refx = params[p, P_REFX]
    refy = params[p, P_REFY]
    collision = 0.0
    any_push = False
    for i in range(n_agents):
        for j in range(i + 1, n_agents):
            dx = agents[A_X, i, b] - agents[A_X, j, b]
            dy = agents[A_Y, i, b] - agents[A_Y, j, b]
            d2 = dx * dx + dy * dy
            if d2 >= avoid2:
                continue
            if not any_push:
                for k in range(n_agents):
                    push[b, k, 0] = 0.0
                    push[b, k, 1] = 0.0
                any_push = True
            if d2 < safe2:
                d = math.sqrt(d2)
                for k in (i, j):
                    cos_ref = agents[A_COS, k, b] * refx + agents[A_SIN, k, b] * refy
                    cos_ref = min(max(cos_ref, -1.0), 1.0)
                    collision += -alpha * d - beta_pi * math.acos(cos_ref)  # Eq. 6
            if d2 > 0.0:
                fx = gain * dx / d2  # Eq. 3
                fy = gain * dy / d2
                push[b, i, 0] += fx
                push[b, i, 1] += fy
                push[b, j, 0] -= fx
                push[b, j, 1] -= fy
    if any_push:
        for i in range(n_agents):
            x = agents[A_X, i, b] + push[b, i, 0]  # Eq. 4
            y = agents[A_Y, i, b] + push[b, i, 1]
            agents[A_X, i, b] = min(max(x, 0.0), width)
            agents[A_Y, i, b] = min(max(y, 0.0), height)
    return collision


@njit(cache=True, error_model="numpy")
def step_kernel(actions, tables, state, scratch, out):
    """One step of every env (SPEC §1 steps 1-8), writing the fresh outputs of every env into
    out (StepOut); finished envs get zero reward and are left unchanged."""
    params, pidx, envp, t_max = tables.params, tables.pidx, tables.envp, tables.t_max
    s = state
    agents, rng, rings, sensor = s.agents, s.rng, s.rings, s.sensor
    live, live_xy, n_live = s.live, s.live_xy, s.n_live
    push, yawed, moved = scratch.push, scratch.yawed, scratch.moved
    n_agents, n_batch = agents.shape[1], agents.shape[2]
    # Each agent's yaw row, looked up first: a load at a data-dependent index inside the move
    # loop would keep it from vectorizing. Unsigned indices skip the negative-index checks
    # (step_checked has checked the actions; pidx is built non-negative).
    for i in range(n_agents):
        for b in range(n_batch):
            a = uint64(actions[b, i])
            p = uint64(pidx[b])
            yawed[0, i, b] = tables.yaw[p, a, 0]
            yawed[1, i, b] = tables.yaw[p, a, 1]
            yawed[2, i, b] = tables.yaw[p, a, 2]
    if tables.obstacles:
        # SPEC §7: a move into an obstacle keeps this position (and contact flag).
        for plane in (A_X, A_Y, A_CONTACT):
            scratch.prev[plane] = agents[plane]
    # 1-2. Turn, move, clip to the area, every env at once; a clipped move costs r_p (once per
    # contact under "once").
    if tables.rules:
        _move_rules(s.done, envp, yawed, agents, moved)
    else:
        _move(s.done, envp, yawed, agents, moved)
    # SPEC §7, every env at once (no draws, or draws from each env's own stream before its
    # detection draws): moves into obstacles undone, then the live targets move.
    if tables.obstacles:
        _block_all(tables, s, scratch)
    if tables.motion:
        _move_live(tables, s)

    # Steps 3-8 env by env in one pass: with the move out of it, one pass measured faster than
    # two (with the move in it too, the loop body ran ~40 % slower; register pressure).
    for b in range(n_batch):
        p = pidx[b]
        if s.done[b]:
            out.reward[b] = 0.0
            for c in range(N_COMPONENTS):
                out.components[b, c] = 0.0
            continue

        # 3-4. Collision penalty and avoidance push, both from the positions after the move.
        # Pairs farther apart than D_a neither collide nor push: only when _closest found a pair
        # closer the pairs are gone through one by one.
        collision = 0.0
        if moved[M_CLOSEST2, b] < params[p, P_AVOID2]:
            collision = _avoid(b, p, params, envp, agents, push)
            if tables.obstacles:
                _block(b, p, params, s, scratch.prev)  # a push is no move: undone, not counted

        n_paid = moved[M_PAID, b]
        boundary = params[p, P_RP] * n_paid if n_paid > 0 else 0.0

        # 5. Detection on the final positions: draws only for live targets within R_v of some
        # agent, in increasing target order; a target is found once however many agents see it.
        _scan(b, p, params, s)
        step = s.t[b] + 1
        det_r2 = params[p, P_DET_R2]
        p_d = params[p, P_PD]
        n = n_live[b]
        n_new = 0
        in_range = 0  # bit 5 of some agent: a live target is within R_v of it
        for i in range(n_agents):
            sensor[b, i] = 0.0
            in_range |= rings[b, i] & 32
        for k in range(n if in_range else 0):
            tx = live_xy[b, 0, k]
            ty = live_xy[b, 1, k]
            hit = False
            for i in range(n_agents):
                if rings[b, i] & 32 == 0:
                    continue
                dx = tx - agents[A_X, i, b]
                dy = ty - agents[A_Y, i, b]
                if dx * dx + dy * dy <= det_r2:
                    if uniform(rng[b]) < p_d:
                        sensor[b, i] = 1.0
                        hit = True
            if hit:
                j = live[b, k]
                s.found[b, j] = True
                s.found_step[b, j] = step
                live[b, k] = -1  # dropped from the list below
                n_new += 1
        p_f = params[p, P_PF]
        for i in range(n_agents):
            if rings[b, i] & 32 == 0:
                sensor[b, i] = 1.0 if uniform(rng[b]) < p_f else 0.0  # false alarm: the flag only

        # 6. Odor over the targets still unfound: a find drops them from the live list first.
        if n_new > 0:
            kept = 0
            for k in range(n):
                if live[b, k] >= 0:
                    live[b, kept] = live[b, k]
                    live_xy[b, 0, kept] = live_xy[b, 0, k]
                    live_xy[b, 1, kept] = live_xy[b, 1, k]
                    kept += 1
            n_live[b] = kept
            _pad(b, live_xy, kept)
            _scan(b, p, params, s)
        odor_sum = _odor(b, p, params, s)

        # 7-8. Team reward (Eq. 7) and episode end.
        s.t[b] = step
        all_found = n_live[b] == 0
        movement = params[p, P_RM] * n_agents
        find = 0.0
        all_bonus = 0.0
        if n_new > 0:
            find = params[p, P_R1] * n_agents * n_new
            if all_found:
                all_bonus = params[p, P_R2]
        presence = 0.0
        s.terminated[b] = all_found
        s.truncated[b] = (not all_found) and step >= t_max
        if all_found or step >= t_max:
            s.done[b] = True
            presence = -params[p, P_RHO] * step / t_max  # ρ·R_p, R_p = -t/T_max
        out.components[b, 0] = movement
        out.components[b, 1] = odor_sum
        out.components[b, 2] = find
        out.components[b, 3] = all_bonus
        out.components[b, 4] = boundary
        out.components[b, 5] = collision
        out.components[b, 6] = presence
        out.reward[b] = movement + odor_sum + find + all_bonus + boundary + collision + presence

    # One pass writes the fresh outputs of every env, finished or not.
    observe_kernel(tables, state, out.obs, out.sensor, out.odor)
    if tables.obstacles:
        observe_obstacles(tables, state, scratch, out.obs)


@njit(cache=True, error_model="numpy")
def step_checked(env, actions, reward, components, obs, sensor_out, odor_out):
    """step_kernel after checking every action is in [0, n_actions); False (and no change)
    otherwise. One call from Python instead of two: dispatch costs as much as small steps."""
    tables = env.tables
    if not actions_valid(actions, tables.n_actions):
        return False
    out = StepOut(reward, components, obs, sensor_out, odor_out)
    step_kernel(actions, tables, env.state, env.scratch, out)
    return True


@njit(cache=True, error_model="numpy")
def _step_chunk(env, actions, out, lo, hi):
    """step_kernel on envs lo..hi-1: the records' views, each along its batch axis."""
    t, s, w = env.tables, env.state, env.scratch
    tables = EnvTables(
        t.params,
        t.pidx[lo:hi],
        t.yaw,
        t.envp[:, lo:hi],
        t.start[lo:hi],
        t.base[lo:hi],
        t.t_max,
        t.n_actions,
        t.rules,
        t.motion,
        t.obstacles,
    )
    state = EnvState(
        s.agents[:, :, lo:hi],
        s.target_pos[lo:hi],
        s.found[lo:hi],
        s.found_step[lo:hi],
        s.t[lo:hi],
        s.done[lo:hi],
        s.terminated[lo:hi],
        s.truncated[lo:hi],
        s.sensor[lo:hi],
        s.odor[lo:hi],
        s.live[lo:hi],
        s.live_xy[lo:hi],
        s.n_live[lo:hi],
        s.rings[lo:hi],
        s.rng[lo:hi],
        s.target_vel[lo:hi],
        s.obstacles[lo:hi],
        s.contacts[lo:hi],
        s.obstacle_xy[:, :, lo:hi],
    )
    scratch = Scratch(
        w.push[lo:hi],
        w.yawed[:, :, lo:hi],
        w.moved[:, lo:hi],
        w.prev[:, :, lo:hi],
        w.nearest[:, lo:hi],
    )
    part = StepOut(
        out.reward[lo:hi],
        out.components[lo:hi],
        out.obs[lo:hi],
        out.sensor[lo:hi],
        out.odor[lo:hi],
    )
    step_kernel(actions[lo:hi], tables, state, scratch, part)


@njit(cache=True, error_model="numpy", parallel=True)
def step_kernel_parallel(env, n_chunks, actions, reward, components, obs, sensor_out, odor_out):
    """step_checked over n_chunks slices of the batch in parallel threads; envs share nothing
    (own RNG stream, own scratch rows), so the numbers equal the single-thread kernel's."""
    if not actions_valid(actions, env.tables.n_actions):
        return False
    out = StepOut(reward, components, obs, sensor_out, odor_out)
    n_batch = env.state.agents.shape[2]
    size = (n_batch + n_chunks - 1) // n_chunks
    for c in prange(n_chunks):
        lo = c * size
        hi = min(lo + size, n_batch)
        if lo >= hi:
            continue
        _step_chunk(env, actions, out, lo, hi)
    return True


@njit(cache=True, error_model="numpy")
def state_kernel(env, out):
    """Global state [B, S]: agents' (x/m, y/n, cos φ, sin φ), targets' (x/m, y/n, found), t/T,
    obstacles' (x/m, y/n, R_O/m) (SPEC §7)."""
    tables, s = env.tables, env.state
    agents, target_pos, found = s.agents, s.target_pos, s.found
    n_agents, n_batch = agents.shape[1], agents.shape[2]
    n_targets = found.shape[1]
    for b in range(n_batch):
        p = tables.pidx[b]
        inv_w = tables.params[p, P_INV_W]
        inv_h = tables.params[p, P_INV_H]
        k = 0
        for i in range(n_agents):
            out[b, k] = agents[A_X, i, b] * inv_w
            out[b, k + 1] = agents[A_Y, i, b] * inv_h
            out[b, k + 2] = agents[A_COS, i, b]
            out[b, k + 3] = agents[A_SIN, i, b]
            k += 4
        for j in range(n_targets):
            out[b, k] = target_pos[b, j, 0] * inv_w
            out[b, k + 1] = target_pos[b, j, 1] * inv_h
            out[b, k + 2] = 1.0 if found[b, j] else 0.0
            k += 3
        out[b, k] = s.t[b] / tables.t_max
        radius = tables.params[p, P_OBST_R] * inv_w
        for q in range(s.obstacles.shape[1]):
            out[b, k + 1] = s.obstacles[b, q, 0] * inv_w
            out[b, k + 2] = s.obstacles[b, q, 1] * inv_h
            out[b, k + 3] = radius
            k += 3
