"""Batched numba kernels of the search model (paper §3, SPEC §1 steps 1-8).

State lives in arrays with a leading batch axis B; every env b has its own parameter row
params[b] (so a population of configs steps in one call) and its own RNG stream rng[b].
Random draws per step, in this order, for each env: for each target j unfound at the start
of the step, for each agent i within R_v of it, one uniform (detection); then for each agent
with no such target within R_v, one uniform (false alarm). Reset: the layout draws of generator.py.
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
N_PARAMS = 31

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
def _ring(p, b, d2):
    """Odor of one target at squared distance d2 (Eq. 5); 0 inside the innermost edge."""
    if d2 <= p[b, P_EDGE2] or d2 > p[b, P_EDGE2 + 3]:
        return 0.0
    if d2 <= p[b, P_EDGE2 + 1]:
        return p[b, P_ODOR]
    if d2 <= p[b, P_EDGE2 + 2]:
        return p[b, P_ODOR + 1]
    return p[b, P_ODOR + 2]


@njit(cache=True, error_model="numpy", inline="always")
def _odor(b, params, agent_pos, target_pos, found, odor):
    """Each agent's odor: max ring over unfound targets (SPEC §1 step 6); 0 if none."""
    n_agents = agent_pos.shape[1]
    n_targets = target_pos.shape[1]
    total = 0.0
    for i in range(n_agents):
        xi = agent_pos[b, i, 0]
        yi = agent_pos[b, i, 1]
        best = -math.inf
        for j in range(n_targets):
            if found[b, j]:
                continue
            dx = target_pos[b, j, 0] - xi
            dy = target_pos[b, j, 1] - yi
            r = _ring(params, b, dx * dx + dy * dy)
            if r > best:
                best = r
        if best == -math.inf:
            best = 0.0
        odor[b, i] = best
        total += best
    return total


@njit(cache=True, error_model="numpy", inline="always")
def _observe(b, params, t_max, agent_pos, hcos, hsin, found, t, sensor, odor, obs):
    """Observation rows of env b (SPEC §1 layout)."""
    n_agents = agent_pos.shape[1]
    n_targets = found.shape[1]
    inv_w = 1.0 / params[b, P_WIDTH]
    inv_h = 1.0 / params[b, P_HEIGHT]
    n_found = 0
    for j in range(n_targets):
        if found[b, j]:
            n_found += 1
    frac = n_found / n_targets
    tt = t[b] / t_max
    inv_odor = 1.0 / params[b, P_ODOR_NORM]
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


@njit(cache=True, error_model="numpy")
def actions_valid(actions, n_actions):
    """True when every action is in [0, n_actions)."""
    for a in actions.flat:
        if a < 0 or a >= n_actions:
            return False
    return True


@njit(cache=True, error_model="numpy")
def wrap_angle(phi):
    """Heading into [-π, π)."""
    return phi - 2.0 * math.pi * math.floor((phi + math.pi) / (2.0 * math.pi))


@njit(cache=True, error_model="numpy")
def reset_kernel(
    mask,
    params,
    t_max,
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
    obs,
):
    """Start a new episode in every env b with mask[b]; the others are left untouched."""
    n_batch, n_agents = heading.shape
    n_targets = found.shape[1]
    for b in range(n_batch):
        if not mask[b]:
            continue
        h0 = params[b, P_HEADING0]
        for i in range(n_agents):
            agent_pos[b, i, 0] = start_pos[b, i, 0]
            agent_pos[b, i, 1] = start_pos[b, i, 1]
            heading[b, i] = h0
            hcos[b, i] = math.cos(h0)
            hsin[b, i] = math.sin(h0)
            sensor[b, i] = 0.0
        episode_targets(
            rng[b],
            int(params[b, P_MODE]),
            params[b, P_DETER] != 0.0,
            params[b, P_JITTER],
            params[b, P_MIX],
            params[b, P_WIDTH],
            params[b, P_HEIGHT],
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
        _odor(b, params, agent_pos, target_pos, found, odor)
        _observe(b, params, t_max, agent_pos, hcos, hsin, found, t, sensor, odor, obs)


@njit(cache=True, error_model="numpy")
def observe_kernel(
    params, t_max, agent_pos, heading, hcos, hsin, target_pos, found, t, sensor, odor, obs
):
    """Recompute headings' cos/sin, odor and observations of all envs (after set_state)."""
    n_batch, n_agents = heading.shape
    for b in range(n_batch):
        for i in range(n_agents):
            hcos[b, i] = math.cos(heading[b, i])
            hsin[b, i] = math.sin(heading[b, i])
        _odor(b, params, agent_pos, target_pos, found, odor)
        _observe(b, params, t_max, agent_pos, hcos, hsin, found, t, sensor, odor, obs)


@njit(cache=True, error_model="numpy")
def step_kernel(
    actions,
    params,
    yaw,
    t_max,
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
    reward,
    components,
    obs,
    push,
    seen,
    nearest,
):
    """One step of every env (SPEC §1 steps 1-8); finished envs get zero reward, no change.

    yaw[b, a] = (Δφ, cos Δφ, sin Δφ) of action a; push, seen, nearest are scratch rows. One
    flat loop over b: a helper call per env with this many arrays costs more than the step.
    """
    n_batch, n_agents = heading.shape
    n_targets = found.shape[1]
    for b in range(n_batch):
        for c in range(components.shape[1]):
            components[b, c] = 0.0
        if done[b]:
            reward[b] = 0.0
            continue
        width = params[b, P_WIDTH]
        height = params[b, P_HEIGHT]
        speed = params[b, P_SPEED]

        # 1-2. Turn, move, clip to the area (Eq. 1-2); a clipped move costs r_p.
        n_clipped = 0
        for i in range(n_agents):
            a = actions[b, i]
            heading[b, i] = wrap_angle(heading[b, i] + yaw[b, a, 0])  # Eq. 2
            # cos/sin of φ + Δφ by the angle-sum rule: two trig calls per agent would cost ~40 %
            # of the whole step; the rounding drift stays below 1e-13 over an episode.
            c0 = hcos[b, i]
            s0 = hsin[b, i]
            c = c0 * yaw[b, a, 1] - s0 * yaw[b, a, 2]
            s = s0 * yaw[b, a, 1] + c0 * yaw[b, a, 2]
            hcos[b, i] = c
            hsin[b, i] = s
            x = agent_pos[b, i, 0] + speed * c  # Eq. 2
            y = agent_pos[b, i, 1] + speed * s
            if x < 0.0 or x > width or y < 0.0 or y > height:
                n_clipped += 1
                x = min(max(x, 0.0), width)
                y = min(max(y, 0.0), height)
            agent_pos[b, i, 0] = x
            agent_pos[b, i, 1] = y

        # 3-4. Collision penalty and avoidance push, both from the positions after the move.
        safe = params[b, P_SAFE]
        safe2 = safe * safe
        avoid2 = params[b, P_AVOID] * params[b, P_AVOID]
        gain = safe * params[b, P_AVOID_FACTOR] * speed  # R_s·f_a·V_R of Eq. 3
        alpha = params[b, P_ALPHA]
        beta_pi = params[b, P_BETA] / math.pi
        refx = params[b, P_REFX]
        refy = params[b, P_REFY]
        collision = 0.0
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

        # 5-6. Detection and odor on the final positions, in one pass over the targets: whether
        # target j is found this step depends only on the draws for j, so its odor is known
        # right after them. A target is found once however many agents see it.
        step = t[b] + 1
        det_r2 = params[b, P_DET_R2]
        far2 = params[b, P_EDGE2 + 3]  # beyond the outer ring edge a target smells of 0
        p_d = params[b, P_PD]
        n_new = 0
        n_found = 0
        some_far = False  # a target beyond every agent's outer ring: each agent's max sees 0
        for i in range(n_agents):
            seen[b, i] = 0
            odor[b, i] = -math.inf
        # Squared distance of each target to its nearest agent: most targets are far from
        # every agent, and this branch-free pass lets the loop below skip them at once.
        for j in range(n_targets):
            dx = target_pos[b, j, 0] - agent_pos[b, 0, 0]
            dy = target_pos[b, j, 1] - agent_pos[b, 0, 1]
            nearest[b, j] = dx * dx + dy * dy
        for i in range(1, n_agents):
            xi = agent_pos[b, i, 0]
            yi = agent_pos[b, i, 1]
            for j in range(n_targets):
                dx = target_pos[b, j, 0] - xi
                dy = target_pos[b, j, 1] - yi
                nearest[b, j] = min(nearest[b, j], dx * dx + dy * dy)
        for j in range(n_targets):
            if found[b, j]:
                n_found += 1
                continue
            if nearest[b, j] > far2 and nearest[b, j] > det_r2:
                some_far = True
                continue
            tx = target_pos[b, j, 0]
            ty = target_pos[b, j, 1]
            hit_j = False
            for i in range(n_agents):
                dx = tx - agent_pos[b, i, 0]
                dy = ty - agent_pos[b, i, 1]
                if dx * dx + dy * dy <= det_r2:
                    if uniform(rng[b]) < p_d:
                        seen[b, i] = 2
                        hit_j = True
                    elif seen[b, i] == 0:
                        seen[b, i] = 1
            if hit_j:
                found[b, j] = True
                found_step[b, j] = step
                n_new += 1
                n_found += 1
            else:
                for i in range(n_agents):
                    dx = tx - agent_pos[b, i, 0]
                    dy = ty - agent_pos[b, i, 1]
                    r = _ring(params, b, dx * dx + dy * dy)  # Eq. 5, max over unfound targets
                    if r > odor[b, i]:
                        odor[b, i] = r
        p_f = params[b, P_PF]
        odor_sum = 0.0
        for i in range(n_agents):
            if seen[b, i] == 0:
                hit = uniform(rng[b]) < p_f  # false alarm: the flag only
            else:
                hit = seen[b, i] == 2
            sensor[b, i] = 1.0 if hit else 0.0
            if odor[b, i] == -math.inf or (some_far and odor[b, i] < 0.0):
                odor[b, i] = 0.0
            odor_sum += odor[b, i]

        # 7-8. Team reward (Eq. 7) and episode end.
        t[b] = step
        all_found = n_found == n_targets
        components[b, 0] = params[b, P_RM] * n_agents
        components[b, 1] = odor_sum
        if n_new > 0:
            components[b, 2] = params[b, P_R1] * n_agents * n_new
            if all_found:
                components[b, 3] = params[b, P_R2]
        if n_clipped > 0:
            components[b, 4] = params[b, P_RP] * n_clipped
        components[b, 5] = collision
        terminated[b] = all_found
        truncated[b] = (not all_found) and step >= t_max
        if all_found or step >= t_max:
            done[b] = True
            components[b, 6] = -params[b, P_RHO] * step / t_max  # ρ·R_p, R_p = -t/T_max
        total = 0.0
        for c in range(components.shape[1]):
            total += components[b, c]
        reward[b] = total
        _observe(b, params, t_max, agent_pos, hcos, hsin, found, t, sensor, odor, obs)


@njit(cache=True, error_model="numpy", parallel=True)
def step_kernel_parallel(
    n_chunks,
    actions,
    params,
    yaw,
    t_max,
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
    reward,
    components,
    obs,
    push,
    seen,
    nearest,
):
    """step_kernel over n_chunks slices of the batch in parallel threads; envs share nothing
    (own RNG stream, own scratch rows), so the numbers equal the single-thread kernel's."""
    n_batch = heading.shape[0]
    size = (n_batch + n_chunks - 1) // n_chunks
    for c in prange(n_chunks):
        lo = c * size
        hi = min(lo + size, n_batch)
        if lo >= hi:
            continue
        step_kernel(
            actions[lo:hi],
            params[lo:hi],
            yaw[lo:hi],
            t_max,
            rng[lo:hi],
            agent_pos[lo:hi],
            heading[lo:hi],
            hcos[lo:hi],
            hsin[lo:hi],
            target_pos[lo:hi],
            found[lo:hi],
            found_step[lo:hi],
            t[lo:hi],
            done[lo:hi],
            terminated[lo:hi],
            truncated[lo:hi],
            sensor[lo:hi],
            odor[lo:hi],
            reward[lo:hi],
            components[lo:hi],
            obs[lo:hi],
            push[lo:hi],
            seen[lo:hi],
            nearest[lo:hi],
        )


@njit(cache=True, error_model="numpy")
def state_kernel(params, t_max, agent_pos, hcos, hsin, target_pos, found, t, out):
    """Global state [B, S]: agents' (x/m, y/n, cos φ, sin φ), targets' (x/m, y/n, found), t/T."""
    n_batch, n_agents = hcos.shape
    n_targets = found.shape[1]
    for b in range(n_batch):
        inv_w = 1.0 / params[b, P_WIDTH]
        inv_h = 1.0 / params[b, P_HEIGHT]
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
