"""One search episode in plain Python loops: the test oracle and the benchmark baseline.

Written from the paper and SPEC §1 (and §7's moving targets and obstacles) directly off an
EnvConfig, sharing only the RNG functions with the kernels, so it consumes the same draws in
the same order (see kernels.py, motion.py and obstacles.py).
"""

from __future__ import annotations

import math

import numpy as np

from mtsearch.config import EnvConfig, start_positions
from mtsearch.env import kernels as K
from mtsearch.env.generator import LAYOUT_STREAM
from mtsearch.env.kernels import COMPONENTS
from mtsearch.env.types import EnvState
from mtsearch.rng import normal_pair, seed_stream, uniform

MAX_DRAWS = 1000  # SPEC §7: draws per obstacle before a layout starts over
OUTSIDE = 1.0 + 1e-12  # a point put on a rim lands a hair outside it


def _wrap(phi: float) -> float:
    return phi - 2.0 * math.pi * math.floor((phi + math.pi) / (2.0 * math.pi))


def _clip(v: float, hi: float) -> float:
    return min(max(v, 0.0), hi)


def _d2(x: float, y: float, a: float, b: float) -> float:
    return (x - a) * (x - a) + (y - b) * (y - b)


def _mirror(v: float, u: float, hi: float) -> tuple[float, float]:
    """Position v reflected back into [0, hi] at a wall, its velocity u flipped if so."""
    if v < 0.0:
        return -v, -u
    if v > hi:
        return 2.0 * hi - v, -u
    return v, u


def _stream(seed: int, stream: int) -> np.ndarray:
    rng = np.empty(4, dtype=np.uint64)
    seed_stream(rng, np.uint64(seed), np.uint64(stream))
    return rng


class ReferenceEnv:
    """The episode stream (seed, stream) of BatchedSearchEnv, one env, in Python.

    Like the batched env, call reset() before the first step.
    """

    def __init__(self, config: EnvConfig, seed: int = 0, stream: int = 0) -> None:
        self.cfg = config
        self.rng = _stream(seed, stream)
        c = config
        if c.target_mode == 2 and c.fixed_targets is not None:
            self.base = [list(p) for p in c.fixed_targets]
        else:
            layout_seed = c.fixed_layout_seed if c.target_mode == 2 else seed
            lrng = _stream(layout_seed, LAYOUT_STREAM)
            self.base = [self._uniform_point(lrng) for _ in range(c.n_targets)]

    def _uniform_point(self, rng: np.ndarray) -> list[float]:
        x = uniform(rng) * self.cfg.width
        y = uniform(rng) * self.cfg.height
        return [x, y]

    def _jittered(self, p: list[float]) -> list[float]:
        j = self.cfg.target_jitter
        x = p[0] + j * (2.0 * uniform(self.rng) - 1.0)
        y = p[1] + j * (2.0 * uniform(self.rng) - 1.0)
        return [_clip(x, self.cfg.width), _clip(y, self.cfg.height)]

    def reset(self) -> np.ndarray:
        c = self.cfg
        self.pos = [list(p) for p in start_positions(c)]
        self.heading = [_wrap(c.initial_heading)] * c.n_agents
        self._unit_headings()
        # SPEC §7: the obstacles first, then the targets, kept out of them.
        self.obstacles = self._place_obstacles() if c.n_obstacles else []
        mode = c.target_mode
        if mode == "mix":
            mode = 0 if uniform(self.rng) < c.mix_prob_mode0 else 1
            deter = False
        else:
            deter = c.deter
        if mode == 1:
            self.targets = [self._uniform_point(self.rng) for _ in range(c.n_targets)]
        elif mode == 0 and not deter:
            self.targets = [self._jittered(p) for p in self.base]
        else:
            self.targets = [list(p) for p in self.base]
        for p in self.targets:
            self._keep_out(p, redraw=mode == 1)
        self.vel = [[0.0, 0.0] for _ in range(c.n_targets)]  # walks start at rest
        if c.target_motion == "drift":
            self.vel = [self._drift_velocity() for _ in range(c.n_targets)]
        self.contacts = 0
        self.found = [False] * c.n_targets
        self.found_step = [-1] * c.n_targets
        self.t = 0
        self.done = self.terminated = self.truncated = False
        self.sensor = [0.0] * c.n_agents
        self.contact = [False] * c.n_agents
        self.odor = self._odor()
        return self.observe()

    def _place_obstacles(self) -> list[list[float]]:
        """SPEC §7: centres uniform R_O from the walls, 2·R_O + gap apart, R_O + D_a from the
        starts; MAX_DRAWS draws per obstacle, else the layout starts over."""
        c = self.cfg
        r = c.obstacle_radius
        starts = start_positions(c)
        while True:
            placed: list[list[float]] = []
            for _ in range(c.n_obstacles):
                for _ in range(MAX_DRAWS):
                    x = r + uniform(self.rng) * (c.width - 2.0 * r)
                    y = r + uniform(self.rng) * (c.height - 2.0 * r)
                    near = (r + c.avoidance_distance) * (r + c.avoidance_distance)
                    apart = (2.0 * r + c.obstacle_gap) * (2.0 * r + c.obstacle_gap)
                    if all(_d2(x, y, a, b) >= near for a, b in starts) and all(
                        _d2(x, y, a, b) >= apart for a, b in placed
                    ):
                        placed.append([x, y])
                        break
                else:
                    break
            if len(placed) == c.n_obstacles:
                return placed

    def _inside(self, x: float, y: float) -> int:
        r2 = self.cfg.obstacle_radius**2
        for k, (a, b) in enumerate(self.obstacles):
            if _d2(x, y, a, b) < r2:
                return k
        return -1

    def _keep_out(self, p: list[float], redraw: bool) -> None:
        """A target inside an obstacle: redrawn (uniform layouts) or put on the rim."""
        k = self._inside(*p)
        while k >= 0 and redraw:
            p[:] = self._uniform_point(self.rng)
            k = self._inside(*p)
        if k >= 0:
            a, b = self.obstacles[k]
            d = math.hypot(p[0] - a, p[1] - b)
            ux, uy = ((p[0] - a) / d, (p[1] - b) / d) if d > 0 else (1.0, 0.0)
            r = self.cfg.obstacle_radius
            p[:] = [a + r * OUTSIDE * ux, b + r * OUTSIDE * uy]

    def _drift_velocity(self) -> list[float]:
        """SPEC §7 (DSSE): the mean of c and a copy of c turned and scaled at random."""
        c = self.cfg
        cx = c.current_speed * math.cos(c.current_heading)
        cy = c.current_speed * math.sin(c.current_heading)
        turn = c.drift_spread * (2.0 * uniform(self.rng) - 1.0)
        scale = c.drift_scale_min + (c.drift_scale_max - c.drift_scale_min) * uniform(self.rng)
        rx = scale * (cx * math.cos(turn) - cy * math.sin(turn))
        ry = scale * (cx * math.sin(turn) + cy * math.cos(turn))
        return [0.5 * (cx + rx), 0.5 * (cy + ry)]

    def set_state(
        self,
        agent_pos=None,
        heading=None,
        target_pos=None,
        found=None,
        t=None,
        contact=None,
        target_vel=None,
        obstacles=None,
    ):
        if agent_pos is not None:
            self.pos = [[float(x), float(y)] for x, y in agent_pos]
        if heading is not None:
            self.heading = [_wrap(float(h)) for h in heading]
            self._unit_headings()
        if target_pos is not None:
            self.targets = [[float(x), float(y)] for x, y in target_pos]
        if t is not None:
            self.t = int(t)
        if found is not None:
            for j, f in enumerate(found):
                if f and not self.found[j]:
                    self.found_step[j] = self.t
                if not f:
                    self.found_step[j] = -1
            self.found = [bool(f) for f in found]
        if contact is not None:
            self.contact = [bool(k) for k in contact]
        if target_vel is not None:
            self.vel = [[float(x), float(y)] for x, y in target_vel]
        if obstacles is not None:
            self.obstacles = [[float(x), float(y)] for x, y in obstacles]
        self.sensor = [0.0] * self.cfg.n_agents
        self.done = self.terminated = all(self.found)
        self.truncated = False
        self.odor = self._odor()
        return self.observe()

    def _unit_headings(self) -> None:
        """(cos φ, sin φ) per agent; steps then turn them by the angle-sum rule."""
        self.hcos = [math.cos(h) for h in self.heading]
        self.hsin = [math.sin(h) for h in self.heading]

    def _ring(self, d: float) -> float:
        e = self.cfg.odor_edges
        v = self.cfg.odor_values
        if d <= e[0] or d > e[3]:  # Eq. 5: 0 within the innermost edge and beyond 20
            return 0.0
        if d <= e[1]:
            return v[0]
        if d <= e[2]:
            return v[1]
        return v[2]

    def _odor(self) -> list[float]:
        out = []
        for x, y in self.pos:
            rings = [
                self._ring(math.dist((x, y), tp))
                for tp, f in zip(self.targets, self.found, strict=True)
                if not f
            ]
            out.append(max(rings) if rings else 0.0)
        return out

    def step(self, actions) -> tuple[np.ndarray, float, bool, bool, dict[str, float]]:
        c = self.cfg
        n = c.n_agents
        comp = dict.fromkeys(COMPONENTS, 0.0)
        if self.done:
            return self.observe(), 0.0, self.terminated, self.truncated, comp
        yaw = c.yaw_actions
        before = [(list(p), k) for p, k in zip(self.pos, self.contact, strict=True)]
        # 1-2: turn and move (Eq. 1-2), clip, r_p per clipped agent under the boundary rule
        # (SPEC §2.1 S6).
        for i in range(n):
            dphi = yaw[int(actions[i])]
            self.heading[i] = _wrap(self.heading[i] + dphi)
            # cos(φ + Δφ), sin(φ + Δφ) by the angle-sum rule, as the kernels compute them.
            cos_phi, sin_phi = self.hcos[i], self.hsin[i]
            self.hcos[i] = cos_phi * math.cos(dphi) - sin_phi * math.sin(dphi)
            self.hsin[i] = sin_phi * math.cos(dphi) + cos_phi * math.sin(dphi)
            x = self.pos[i][0] + c.speed * self.hcos[i]
            y = self.pos[i][1] + c.speed * self.hsin[i]
            out_x = not 0.0 <= x <= c.width
            out_y = not 0.0 <= y <= c.height
            if c.boundary == "reflect":
                # The heading's component normal to the edge hit flips.
                if out_x:
                    self.hcos[i] = -self.hcos[i]
                    self.heading[i] = _wrap(math.pi - self.heading[i])
                if out_y:
                    self.hsin[i] = -self.hsin[i]
                    self.heading[i] = _wrap(-self.heading[i])
            self.pos[i] = [_clip(x, c.width), _clip(y, c.height)]
            # In contact: the move ends on the edge (clipped or not); the push is not a move.
            x, y = self.pos[i]
            contact = x in (0.0, c.width) or y in (0.0, c.height)
            if c.boundary == "once":
                paid = contact and not self.contact[i]  # once per contact
                self.contact[i] = contact
            else:
                paid = out_x or out_y  # every clipped move
            if paid:
                comp["boundary"] += c.boundary_penalty
        # SPEC §7: a move that ends inside an obstacle is not made (the turn is), r_o = r_p;
        # then the unfound targets move.
        blocked = self._block(before)
        self.contacts += blocked
        comp["boundary"] += c.boundary_penalty * blocked
        if c.target_motion != "static":
            self._move_targets()
        # 3: collision penalty per agent of each close pair (Eq. 6).
        rx, ry = c.reference_direction
        rnorm = math.hypot(rx, ry)
        for i in range(n):
            for j in range(i + 1, n):
                d = math.dist(self.pos[i], self.pos[j])
                if d < c.safe_distance:
                    for k in (i, j):
                        hx, hy = self.hcos[k], self.hsin[k]
                        cos_ref = (hx * rx + hy * ry) / (math.hypot(hx, hy) * rnorm)
                        angle = math.acos(min(max(cos_ref, -1.0), 1.0))
                        r_c = -c.collision_alpha * d - c.collision_beta / math.pi * angle  # Eq. 6
                        comp["collision"] += r_c
        # 4: avoidance push from the pre-push positions (Eq. 3-4), then clip.
        pushes = [[0.0, 0.0] for _ in range(n)]
        gain = c.safe_distance * c.avoidance_factor * c.speed
        for i in range(n):
            for j in range(n):
                if i == j:
                    continue
                dx = self.pos[i][0] - self.pos[j][0]
                dy = self.pos[i][1] - self.pos[j][1]
                d2 = dx * dx + dy * dy
                if 0.0 < d2 < c.avoidance_distance**2:
                    pushes[i][0] += gain * dx / d2
                    pushes[i][1] += gain * dy / d2
        for i in range(n):
            self.pos[i] = [
                _clip(self.pos[i][0] + pushes[i][0], c.width),
                _clip(self.pos[i][1] + pushes[i][1], c.height),
            ]
        self._block(before)  # a push into an obstacle is undone; it is no move and costs nothing
        # 5: detection, draws target by target, agent by agent; then false alarms.
        step = self.t + 1
        in_range = [False] * n
        hit = [False] * n
        n_new = 0
        for j in range(c.n_targets):
            if self.found[j]:
                continue
            seen_by = False
            for i in range(n):
                if math.dist(self.pos[i], self.targets[j]) <= c.detection_radius:
                    in_range[i] = True
                    if uniform(self.rng) < c.detection_prob:
                        hit[i] = True
                        seen_by = True
            if seen_by:
                self.found[j] = True
                self.found_step[j] = step
                n_new += 1
        for i in range(n):
            if not in_range[i]:
                hit[i] = uniform(self.rng) < c.false_alarm_prob
        self.sensor = [1.0 if h else 0.0 for h in hit]
        # 6: odor, max ring over unfound targets.
        self.odor = self._odor()
        # 7-8: reward (Eq. 7) and episode end.
        self.t = step
        all_found = all(self.found)
        comp["movement"] = c.movement_cost * n
        comp["odor"] = sum(self.odor)
        comp["find"] = c.find_reward * n * n_new
        if all_found and n_new > 0:
            comp["all_found"] = c.all_found_reward
        self.terminated = all_found
        self.truncated = not all_found and step >= c.max_steps
        self.done = self.terminated or self.truncated
        if self.done:
            comp["presence"] = -c.presence_penalty * step / c.max_steps
        reward = sum(comp[k] for k in COMPONENTS)
        return self.observe(), reward, self.terminated, self.truncated, comp

    def _block(self, before) -> int:
        """Agents inside an obstacle back to their position and contact flag of `before`."""
        blocked = 0
        for i, (x, y) in enumerate(self.pos):
            if self._inside(x, y) >= 0:
                self.pos[i] = list(before[i][0])
                self.contact[i] = before[i][1]
                blocked += 1
        return blocked

    def _move_targets(self) -> None:
        """SPEC §7: every unfound target moves (random walk, drift or evasive)."""
        c = self.cfg
        v_max = c.target_max_speed
        sigma = c.target_accel_ratio * v_max
        for j, p in enumerate(self.targets):
            if self.found[j]:
                continue
            (x, y), (vx, vy) = p, self.vel[j]
            if c.target_motion == "drift":
                x, y = _clip(x + vx, c.width), _clip(y + vy, c.height)  # stops at the edge
            else:
                gx, gy = normal_pair(self.rng)
                vx, vy = vx + sigma * gx, vy + sigma * gy
                if vx * vx + vy * vy > v_max * v_max:
                    f = v_max / math.sqrt(vx * vx + vy * vy)
                    vx, vy = vx * f, vy * f
                away = self._flee(x, y) if c.target_motion == "evasive" else None
                if c.target_motion == "evasive":
                    step = (
                        (c.evasion_speed * away[0], c.evasion_speed * away[1]) if away else (vx, vy)
                    )
                    x, y = _clip(x + step[0], c.width), _clip(y + step[1], c.height)
                else:
                    x, vx = _mirror(x + vx, vx, c.width)
                    y, vy = _mirror(y + vy, vy, c.height)
            if self.obstacles:
                x, y, vx, vy = self._bounce(x, y, vx, vy)
                x, y = _clip(x, c.width), _clip(y, c.height)
            self.targets[j] = [x, y]
            self.vel[j] = [vx, vy]

    def _flee(self, x: float, y: float) -> tuple[float, float] | None:
        """Unit vector away from the nearest agent within R_e, None if there is none."""
        best, away = self.cfg.evasion_radius**2, None
        for ax, ay in self.pos:
            d2 = _d2(x, y, ax, ay)
            if 0.0 < d2 < best:
                best, away = d2, (x - ax, y - ay)
        if away is None:
            return None
        d = math.sqrt(best)
        return away[0] / d, away[1] / d

    def _bounce(self, x, y, vx, vy):
        """Mirrored out of the obstacle it entered, across the rim; normal velocity flipped."""
        k = self._inside(x, y)
        if k < 0:
            return x, y, vx, vy
        a, b = self.obstacles[k]
        d = math.sqrt(_d2(x, y, a, b))
        if d == 0.0:
            return x, y, vx, vy
        nx, ny = (x - a) / d, (y - b) / d
        out = (2.0 * self.cfg.obstacle_radius - d) * OUTSIDE
        vn = vx * nx + vy * ny
        return a + out * nx, b + out * ny, vx - 2.0 * vn * nx, vy - 2.0 * vn * ny

    def _sense(self, i: int) -> list[float]:
        """SPEC §7's obstacle sensor of agent i: surface distance / R_v in [0, 1], bearing."""
        c = self.cfg
        x, y = self.pos[i]
        best, bx, by = math.inf, 0.0, 0.0
        for a, b in self.obstacles:
            dx, dy = a - x, b - y
            if dx * dx + dy * dy < best:
                best, bx, by = dx * dx + dy * dy, dx, dy
        d = math.sqrt(best)
        near = min(max((d - c.obstacle_radius) * (1.0 / c.detection_radius), 0.0), 1.0)
        if d == 0.0:
            return [near, 1.0, 0.0]
        hc, hs = self.hcos[i], self.hsin[i]
        return [near, (bx * hc + by * hs) / d, (by * hc - bx * hs) / d]

    def record(self) -> EnvState:
        """This env's state as the kernels' record (B = 1), from its own lists; the caches the
        kernels derive (DERIVED_FIELDS: live lists, ring bits, obstacle planes) are None."""
        agents = np.zeros((K.N_PLANES, self.cfg.n_agents, 1))
        planes = {
            K.A_X: [p[0] for p in self.pos],
            K.A_Y: [p[1] for p in self.pos],
            K.A_PHI: self.heading,
            K.A_COS: self.hcos,
            K.A_SIN: self.hsin,
            K.A_CONTACT: [float(c) for c in self.contact],
        }
        for plane, values in planes.items():
            agents[plane, :, 0] = values
        return EnvState(
            agents=agents,
            target_pos=np.array([self.targets], dtype=np.float64),
            found=np.array([self.found], dtype=np.bool_),
            found_step=np.array([self.found_step], dtype=np.int64),
            t=np.array([self.t], dtype=np.int64),
            done=np.array([self.done]),
            terminated=np.array([self.terminated]),
            truncated=np.array([self.truncated]),
            sensor=np.array([self.sensor], dtype=np.float64),
            odor=np.array([self.odor], dtype=np.float64),
            live=None,
            live_xy=None,
            n_live=None,
            rings=None,
            rng=self.rng[None].copy(),
            target_vel=np.array([self.vel], dtype=np.float64).reshape(1, -1, 2),
            obstacles=np.array([self.obstacles], dtype=np.float64).reshape(1, -1, 2),
            contacts=np.array([self.contacts], dtype=np.int64),
            obstacle_xy=None,
        )

    def observe(self) -> np.ndarray:
        c = self.cfg
        norm = max(abs(v) for v in c.odor_values) or 1.0
        frac = sum(self.found) / c.n_targets
        rows = []
        for i, (x, y) in enumerate(self.pos):
            row = [x / c.width, y / c.height, self.hcos[i], self.hsin[i]]
            for j, (xj, yj) in enumerate(self.pos):
                if j != i:
                    row += [(xj - x) / c.width, (yj - y) / c.height]
            row += [self.sensor[i], self.odor[i] / norm, frac, self.t / c.max_steps]
            if c.n_obstacles:
                row += self._sense(i)
            rows.append(row)
        return np.array(rows)

    def state(self) -> np.ndarray:
        c = self.cfg
        out = []
        for (x, y), hc, hs in zip(self.pos, self.hcos, self.hsin, strict=True):
            out += [x / c.width, y / c.height, hc, hs]
        for (x, y), f in zip(self.targets, self.found, strict=True):
            out += [x / c.width, y / c.height, 1.0 if f else 0.0]
        out.append(self.t / c.max_steps)
        for x, y in self.obstacles:
            out += [x / c.width, y / c.height, c.obstacle_radius / c.width]
        return np.array(out)
