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
"""

from __future__ import annotations

import math

from numba import njit, prange

from mtsearch.env.generator import episode_targets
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
P_ODOR = 28  # 3 ring values, columns 28..30
# Reciprocals and products the kernels need every step, computed once (same IEEE values).
P_INV_W = 31  # 1 / m
P_INV_H = 32  # 1 / n
P_INV_ODOR = 33  # 1 / P_ODOR_NORM
P_GAIN = 34  # R_s·f_a·V_R of Eq. 3
P_BETA_PI = 35  # β / π of Eq. 6
P_SAFE2 = 36  # R_s²
P_AVOID2 = 37  # D_a²
N_PARAMS = 38

# Live lists are padded to a multiple of this many slots with copies of their last target, so
# the vectorized scan loop runs even for a handful of targets.
LIVE_BLOCK = 8

# Columns of the reward components [B, N_COMPONENTS], in summation order.
COMPONENTS = ("movement", "odor", "find", "all_found", "boundary", "collision", "presence")
N_COMPONENTS = len(COMPONENTS)


def observation_dim(n_agents: int) -> int:
    """Per-agent observation length: pose 4, others 2(N-1), sensor, odor, found, time."""
    return 2 * n_agents + 6


def state_dim(n_agents: int, n_targets: int) -> int:
    """Global state length: every agent's pose, every target's (x, y, found), time."""
    return 4 * n_agents + 3 * n_targets + 1


@njit(cache=True, error_model="numpy", inline="always")
def _scan(b, p, params, agent_pos, live_xy, n_live, rings):
    """Where the live targets of env b lie for each agent, as bit sets rings[b, i].

    Bit r (r = 0..4) is set when a live target is at ring index r of Eq. 5 (0: within the
    innermost edge, 1-3: the three rings, 4: past the outer edge), bit 5 when one is within
    R_v. Branch-free, so the loop over targets vectorizes: most targets are far from every
    agent and then cost no branch. Padding slots repeat a live target: no bit changes.
    """
    n_agents = agent_pos.shape[1]
    n = live_padded(n_live[b])
    edge0 = params[p, P_EDGE2]
    edge1 = params[p, P_EDGE2 + 1]
    edge2 = params[p, P_EDGE2 + 2]
    edge3 = params[p, P_EDGE2 + 3]
    det_r2 = params[p, P_DET_R2]
    for i in range(n_agents):
        xi = agent_pos[b, i, 0]
        yi = agent_pos[b, i, 1]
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
def _odor(b, p, params, rings, odor):
    """Each agent's odor from its ring bits: the max ring value over live targets (SPEC §1
    step 6), 0 if none; returns the sum over agents. Selects, not branches: the bits vary
    from agent to agent and step to step, so branches on them would be mispredicted."""
    # The value of each ring index (Eq. 5): 0 inside the innermost edge and past the outer one.
    v0 = params[p, P_ODOR]
    v1 = params[p, P_ODOR + 1]
    v2 = params[p, P_ODOR + 2]
    total = 0.0
    for i in range(rings.shape[1]):
        bits = rings[b, i]
        best = 0.0 if bits & 1 else -math.inf
        c = v0 if bits & 2 else -math.inf
        best = c if c > best else best
        c = v1 if bits & 4 else -math.inf
        best = c if c > best else best
        c = v2 if bits & 8 else -math.inf
        best = c if c > best else best
        c = 0.0 if bits & 16 else -math.inf
        best = c if c > best else best
        best = 0.0 if best == -math.inf else best  # no live target
        odor[b, i] = best
        total += best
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
def _relist(b, target_pos, found, live, live_xy, n_live):
    """Rebuild the live list of env b from its found flags."""
    n = 0
    for j in range(found.shape[1]):
        if not found[b, j]:
            live[b, n] = j
            live_xy[b, 0, n] = target_pos[b, j, 0]
            live_xy[b, 1, n] = target_pos[b, j, 1]
            n += 1
    n_live[b] = n
    _pad(b, live_xy, n)


@njit(cache=True, error_model="numpy", inline="always")
def _observe(b, p, params, t_max, n_targets, agent_pos, hcos, hsin, n_live, t, sensor, odor, obs):
    """Observation rows of env b (SPEC §1 layout)."""
    n_agents = agent_pos.shape[1]
    inv_w = params[p, P_INV_W]
    inv_h = params[p, P_INV_H]
    frac = (n_targets - n_live[b]) / n_targets
    tt = t[b] / t_max
    inv_odor = params[p, P_INV_ODOR]
    for i in range(n_agents):
        xi = agent_pos[b, i, 0]
        yi = agent_pos[b, i, 1]
        obs[b, i, 0] = xi * inv_w
        obs[b, i, 1] = yi * inv_h
        obs[b, i, 2] = hcos[b, i]
        obs[b, i, 3] = hsin[b, i]
        k = 4
        for j in range(n_agents):
            if j != i:
                obs[b, i, k] = (agent_pos[b, j, 0] - xi) * inv_w
                obs[b, i, k + 1] = (agent_pos[b, j, 1] - yi) * inv_h
                k += 2
        obs[b, i, k] = sensor[b, i]
        obs[b, i, k + 1] = odor[b, i] * inv_odor
        obs[b, i, k + 2] = frac
        obs[b, i, k + 3] = tt


@njit(cache=True, error_model="numpy", inline="always")
def _emit(
    b,
    p,
    params,
    t_max,
    n_targets,
    agent_pos,
    hcos,
    hsin,
    n_live,
    t,
    sensor,
    odor,
    obs,
    sensor_out,
    odor_out,
):
    """Env b's rows of a step's fresh outputs: observations and copies of sensor and odor."""
    _observe(b, p, params, t_max, n_targets, agent_pos, hcos, hsin, n_live, t, sensor, odor, obs)
    for i in range(sensor.shape[1]):
        sensor_out[b, i] = sensor[b, i]
        odor_out[b, i] = odor[b, i]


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


@njit(cache=True, error_model="numpy")
def reset_kernel(
    mask,
    params,
    pidx,
    start_pos,
    base_layout,
    rng,
    agent_pos,
    heading,
    hcos,
    hsin,
    target_pos,
    found,
    found_step,
    t,
    done,
    terminated,
    truncated,
    sensor,
    odor,
    live,
    live_xy,
    n_live,
    rings,
):
    """Start a new episode in every env b with mask[b]; the others are left untouched."""
    n_batch, n_agents = heading.shape
    n_targets = found.shape[1]
    for b in range(n_batch):
        p = pidx[b]
        if not mask[b]:
            continue
        h0 = params[p, P_HEADING0]
        for i in range(n_agents):
            agent_pos[b, i, 0] = start_pos[b, i, 0]
            agent_pos[b, i, 1] = start_pos[b, i, 1]
            heading[b, i] = h0
            hcos[b, i] = math.cos(h0)
            hsin[b, i] = math.sin(h0)
            sensor[b, i] = 0.0
        episode_targets(
            rng[b],
            int(params[p, P_MODE]),
            params[p, P_DETER] != 0.0,
            params[p, P_JITTER],
            params[p, P_MIX],
            params[p, P_WIDTH],
            params[p, P_HEIGHT],
            base_layout[b],
            target_pos[b],
        )
        for j in range(n_targets):
            found[b, j] = False
            found_step[b, j] = -1
        t[b] = 0
        done[b] = False
        terminated[b] = False
        truncated[b] = False
        _relist(b, target_pos, found, live, live_xy, n_live)
        _scan(b, p, params, agent_pos, live_xy, n_live, rings)
        _odor(b, p, params, rings, odor)


@njit(cache=True, error_model="numpy")
def refresh_kernel(
    params,
    pidx,
    agent_pos,
    heading,
    hcos,
    hsin,
    target_pos,
    found,
    live,
    live_xy,
    n_live,
    rings,
    odor,
):
    """Headings' cos/sin, live lists and odor of all envs from the state (after set_state)."""
    n_batch, n_agents = heading.shape
    for b in range(n_batch):
        p = pidx[b]
        for i in range(n_agents):
            hcos[b, i] = math.cos(heading[b, i])
            hsin[b, i] = math.sin(heading[b, i])
        _relist(b, target_pos, found, live, live_xy, n_live)
        _scan(b, p, params, agent_pos, live_xy, n_live, rings)
        _odor(b, p, params, rings, odor)


@njit(cache=True, error_model="numpy")
def observe_kernel(
    params, pidx, t_max, n_targets, agent_pos, hcos, hsin, n_live, t, sensor, odor, obs
):
    """Observations [B, N, D] of all envs, a function of the state alone."""
    for b in range(obs.shape[0]):
        p = pidx[b]
        _observe(
            b, p, params, t_max, n_targets, agent_pos, hcos, hsin, n_live, t, sensor, odor, obs
        )


@njit(cache=True, error_model="numpy")
def step_kernel(
    actions,
    params,
    pidx,
    yaw,
    t_max,
    rng,
    agent_pos,
    heading,
    hcos,
    hsin,
    found,
    found_step,
    t,
    done,
    terminated,
    truncated,
    sensor,
    odor,
    live,
    live_xy,
    n_live,
    rings,
    push,
    reward,
    components,
    obs,
    sensor_out,
    odor_out,
):
    """One step of every env (SPEC §1 steps 1-8), writing the fresh outputs reward [B],
    components [B, C], obs [B, N, D], sensor_out and odor_out [B, N] of every env; finished
    envs get zero reward and are left unchanged.

    yaw[p, a] = (Δφ, cos Δφ, sin Δφ) of action a in config row p; rings and push are scratch rows.
    """
    n_batch, n_agents = heading.shape
    n_targets = found.shape[1]
    for b in range(n_batch):
        p = pidx[b]
        if done[b]:
            reward[b] = 0.0
            for c in range(N_COMPONENTS):
                components[b, c] = 0.0
            continue
        width = params[p, P_WIDTH]
        height = params[p, P_HEIGHT]
        speed = params[p, P_SPEED]

        # 1-2. Turn, move, clip to the area (Eq. 1-2); a clipped move costs r_p.
        n_clipped = 0
        for i in range(n_agents):
            a = actions[b, i]
            heading[b, i] = turn(heading[b, i], yaw[p, a, 0])  # Eq. 2
            # cos/sin of φ + Δφ by the angle-sum rule: two trig calls per agent would cost ~40 %
            # of the whole step; the rounding drift stays below 1e-13 over an episode.
            c0 = hcos[b, i]
            s0 = hsin[b, i]
            c = c0 * yaw[p, a, 1] - s0 * yaw[p, a, 2]
            s = s0 * yaw[p, a, 1] + c0 * yaw[p, a, 2]
            hcos[b, i] = c
            hsin[b, i] = s
            x = agent_pos[b, i, 0] + speed * c  # Eq. 2
            y = agent_pos[b, i, 1] + speed * s
            # Branch-free: agents at a wall make this test a coin flip for the predictor; the
            # clip leaves an inside point unchanged.
            n_clipped += int(x < 0.0) | int(x > width) | int(y < 0.0) | int(y > height)
            agent_pos[b, i, 0] = min(max(x, 0.0), width)
            agent_pos[b, i, 1] = min(max(y, 0.0), height)

        # 3-4. Collision penalty and avoidance push, both from the positions after the move.
        safe2 = params[p, P_SAFE2]
        avoid2 = params[p, P_AVOID2]
        gain = params[p, P_GAIN]  # Eq. 3
        alpha = params[p, P_ALPHA]
        beta_pi = params[p, P_BETA_PI]
        refx = params[p, P_REFX]
        refy = params[p, P_REFY]
        # Pairs farther apart than D_a neither collide nor push: one branch-free pass finds
        # whether any pair is closer, and only then the pairs are gone through one by one.
        closest2 = math.inf
        for i in range(n_agents):
            xi = agent_pos[b, i, 0]
            yi = agent_pos[b, i, 1]
            for j in range(i + 1, n_agents):
                dx = xi - agent_pos[b, j, 0]
                dy = yi - agent_pos[b, j, 1]
                d2 = dx * dx + dy * dy
                closest2 = d2 if d2 < closest2 else closest2
        collision = 0.0
        if closest2 < avoid2:
            any_push = False
            for i in range(n_agents):
                for j in range(i + 1, n_agents):
                    dx = agent_pos[b, i, 0] - agent_pos[b, j, 0]
                    dy = agent_pos[b, i, 1] - agent_pos[b, j, 1]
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
                            cos_ref = min(max(hcos[b, k] * refx + hsin[b, k] * refy, -1.0), 1.0)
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
                    x = agent_pos[b, i, 0] + push[b, i, 0]  # Eq. 4
                    y = agent_pos[b, i, 1] + push[b, i, 1]
                    agent_pos[b, i, 0] = min(max(x, 0.0), width)
                    agent_pos[b, i, 1] = min(max(y, 0.0), height)

        components[b, 4] = params[p, P_RP] * n_clipped if n_clipped > 0 else 0.0
        components[b, 5] = collision

    # Steps 5-8 in a second pass over the batch: with a whole step in one loop body the
    # compiled code ran ~40 % slower (measured; register pressure).
    for b in range(n_batch):
        p = pidx[b]
        if done[b]:
            continue
        # 5. Detection on the final positions: draws only for live targets within R_v of some
        # agent, in increasing target order; a target is found once however many agents see it.
        _scan(b, p, params, agent_pos, live_xy, n_live, rings)
        step = t[b] + 1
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
                dx = tx - agent_pos[b, i, 0]
                dy = ty - agent_pos[b, i, 1]
                if dx * dx + dy * dy <= det_r2:
                    if uniform(rng[b]) < p_d:
                        sensor[b, i] = 1.0
                        hit = True
            if hit:
                j = live[b, k]
                found[b, j] = True
                found_step[b, j] = step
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
            _scan(b, p, params, agent_pos, live_xy, n_live, rings)
        odor_sum = _odor(b, p, params, rings, odor)

        # 7-8. Team reward (Eq. 7) and episode end.
        t[b] = step
        all_found = n_live[b] == 0
        movement = params[p, P_RM] * n_agents
        find = 0.0
        all_bonus = 0.0
        if n_new > 0:
            find = params[p, P_R1] * n_agents * n_new
            if all_found:
                all_bonus = params[p, P_R2]
        boundary = components[b, 4]
        collision = components[b, 5]
        presence = 0.0
        terminated[b] = all_found
        truncated[b] = (not all_found) and step >= t_max
        if all_found or step >= t_max:
            done[b] = True
            presence = -params[p, P_RHO] * step / t_max  # ρ·R_p, R_p = -t/T_max
        components[b, 0] = movement
        components[b, 1] = odor_sum
        components[b, 2] = find
        components[b, 3] = all_bonus
        components[b, 6] = presence
        reward[b] = movement + odor_sum + find + all_bonus + boundary + collision + presence

    # One pass writes the fresh outputs of every env, finished or not.
    for b in range(n_batch):
        _emit(
            b,
            pidx[b],
            params,
            t_max,
            n_targets,
            agent_pos,
            hcos,
            hsin,
            n_live,
            t,
            sensor,
            odor,
            obs,
            sensor_out,
            odor_out,
        )


@njit(cache=True, error_model="numpy")
def step_checked(
    n_actions,
    actions,
    params,
    pidx,
    yaw,
    t_max,
    rng,
    agent_pos,
    heading,
    hcos,
    hsin,
    found,
    found_step,
    t,
    done,
    terminated,
    truncated,
    sensor,
    odor,
    live,
    live_xy,
    n_live,
    rings,
    push,
    reward,
    components,
    obs,
    sensor_out,
    odor_out,
):
    """step_kernel after checking every action is in [0, n_actions); False (and no change)
    otherwise. One call from Python instead of two: dispatch costs as much as small steps."""
    if not actions_valid(actions, n_actions):
        return False
    step_kernel(
        actions,
        params,
        pidx,
        yaw,
        t_max,
        rng,
        agent_pos,
        heading,
        hcos,
        hsin,
        found,
        found_step,
        t,
        done,
        terminated,
        truncated,
        sensor,
        odor,
        live,
        live_xy,
        n_live,
        rings,
        push,
        reward,
        components,
        obs,
        sensor_out,
        odor_out,
    )
    return True


@njit(cache=True, error_model="numpy", parallel=True)
def step_kernel_parallel(
    n_chunks,
    n_actions,
    actions,
    params,
    pidx,
    yaw,
    t_max,
    rng,
    agent_pos,
    heading,
    hcos,
    hsin,
    found,
    found_step,
    t,
    done,
    terminated,
    truncated,
    sensor,
    odor,
    live,
    live_xy,
    n_live,
    rings,
    push,
    reward,
    components,
    obs,
    sensor_out,
    odor_out,
):
    """step_checked over n_chunks slices of the batch in parallel threads; envs share nothing
    (own RNG stream, own scratch rows), so the numbers equal the single-thread kernel's."""
    if not actions_valid(actions, n_actions):
        return False
    n_batch = heading.shape[0]
    size = (n_batch + n_chunks - 1) // n_chunks
    for c in prange(n_chunks):
        lo = c * size
        hi = min(lo + size, n_batch)
        if lo >= hi:
            continue
        step_kernel(
            actions[lo:hi],
            params,
            pidx[lo:hi],
            yaw,
            t_max,
            rng[lo:hi],
            agent_pos[lo:hi],
            heading[lo:hi],
            hcos[lo:hi],
            hsin[lo:hi],
            found[lo:hi],
            found_step[lo:hi],
            t[lo:hi],
            done[lo:hi],
            terminated[lo:hi],
            truncated[lo:hi],
            sensor[lo:hi],
            odor[lo:hi],
            live[lo:hi],
            live_xy[lo:hi],
            n_live[lo:hi],
            rings[lo:hi],
            push[lo:hi],
            reward[lo:hi],
            components[lo:hi],
            obs[lo:hi],
            sensor_out[lo:hi],
            odor_out[lo:hi],
        )
    return True


@njit(cache=True, error_model="numpy")
def state_kernel(params, pidx, t_max, agent_pos, hcos, hsin, target_pos, found, t, out):
    """Global state [B, S]: agents' (x/m, y/n, cos φ, sin φ), targets' (x/m, y/n, found), t/T."""
    n_batch, n_agents = hcos.shape
    n_targets = found.shape[1]
    for b in range(n_batch):
        p = pidx[b]
        inv_w = params[p, P_INV_W]
        inv_h = params[p, P_INV_H]
        k = 0
        for i in range(n_agents):
            out[b, k] = agent_pos[b, i, 0] * inv_w
            out[b, k + 1] = agent_pos[b, i, 1] * inv_h
            out[b, k + 2] = hcos[b, i]
            out[b, k + 3] = hsin[b, i]
            k += 4
        for j in range(n_targets):
            out[b, k] = target_pos[b, j, 0] * inv_w
            out[b, k + 1] = target_pos[b, j, 1] * inv_h
            out[b, k + 2] = 1.0 if found[b, j] else 0.0
            k += 3
        out[b, k] = t[b] / t_max
