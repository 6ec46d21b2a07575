"""The project's PyTorch eager implementation of one FOWM update and one planning call
(docs/learning-algorithm.md §2, §3, §7), written from that description, timed on the weights,
batch and settings `fowm learn bench` saved, on the same libtorch and thread count as the Rust side.

Usage: bench_eager.py DIR   (DIR holds model/pi/target/batch .safetensors and config.json)
Prints one JSON object: median milliseconds per update and per planning call.
"""
import json
import statistics
import sys
import time
from functools import partial

import torch

import fowm_torch as M
from fowm_torch import encode, load

d = sys.argv[1]
cfg = json.load(open(f"{d}/config.json"))
torch.set_num_threads(cfg["threads"])
torch.manual_seed(0)
dev = torch.device(cfg["device"])
W = {k: v.to(dev).requires_grad_(True) for k, v in load(f"{d}/model.safetensors").items()}
P = {k: v.to(dev).requires_grad_(True) for k, v in load(f"{d}/pi.safetensors").items()}
T = {k: v.to(dev) for k, v in load(f"{d}/target.safetensors").items()}
B = {k: v.to(dev) for k, v in load(f"{d}/batch.safetensors").items()}
K, H, cams = cfg["num_q"], cfg["horizon"], cfg["cameras"]
gamma, rho, tau_e = cfg["discount"], cfg["rho"], cfg["expectile"]


dynamics, reward, v = partial(M.dynamics, W), partial(M.reward, W), partial(M.v, W)
pi = partial(M.pi, P)


def qs(w, z, a):
    return M.qs(w, z, a, K)


def pair():
    p = torch.randperm(K)
    return int(p[0]), int(p[1])


opt = torch.optim.Adam(list(W.values()), lr=3e-4)
pi_opt = torch.optim.Adam(list(P.values()), lr=3e-4)
obs = [B[f"image{i}"] for i in range(cams)]
nxt = [B[f"next_image{i}"] for i in range(cams)]
state, next_state = B.get("state"), B.get("next_state")
action, rew, mask, done, weights = B["action"], B["reward"], B["mask"], B["done"], B["weights"]
steps = [0]


def update():
    m = [torch.ones_like(done[0])]
    for t in range(1, H):
        m.append(m[-1] * (1 - done[t - 1]))
    with torch.no_grad():
        z_target = encode(T, nxt, next_state)
        y = rew + gamma * mask * v(encode(W, nxt, next_state))
    z = encode(W, obs, state)
    cons = rl = qv = vv = prio = 0
    latents = []
    for t in range(H):
        a = action[t]
        wt = rho ** t * m[t]
        latents.append(z.detach())
        q_all = torch.stack(qs(W, z, a))
        vz = v(z)
        with torch.no_grad():
            i, j = pair()
            tq = qs(T, z.detach(), a)
            v_target = torch.min(tq[i], tq[j])
        r_hat = reward(z, a)
        z = dynamics(z, a)
        cons = cons + wt * ((z - z_target[t]) ** 2).mean(-1, keepdim=True)
        rl = rl + wt * (r_hat - rew[t]) ** 2
        qv = qv + wt * ((q_all - y[t]) ** 2).sum(0)
        u = v_target - vz
        vv = vv + wt * torch.where(u > 0, tau_e, 1 - tau_e) * u ** 2
        prio = prio + (wt * (q_all - y[t]).abs().sum(0)).detach()
    total = cfg["consistency_coef"] * cons + cfg["reward_coef"] * rl + cfg["value_coef"] * (qv + vv)
    objective = (weights.unsqueeze(-1) * total).mean() / H
    opt.zero_grad(set_to_none=True)
    objective.backward()
    torch.nn.utils.clip_grad_norm_(list(W.values()), 10.0)
    opt.step()
    new_prio = (prio.squeeze(-1).clamp(max=1e4) + 1e-6).cpu()  # written back to the buffer
    lat = torch.stack(latents)
    pl = 0
    for t in range(H):
        zt, a = lat[t], action[t]
        with torch.no_grad():
            i, j = pair()
            tq = qs(T, zt, a)
            wgt = torch.clamp(torch.exp(cfg["awr_beta"] * (torch.min(tq[i], tq[j]) - v(zt))), max=100.0)
        log_pi = -0.5 * ((pi(zt) - a) ** 2).sum(-1, keepdim=True)
        pl = pl + rho ** t * (wgt * log_pi).mean()
    pl = -pl / H
    pi_opt.zero_grad(set_to_none=True)
    pl.backward()
    torch.nn.utils.clip_grad_norm_(list(P.values()), 10.0)
    pi_opt.step()
    if steps[0] % 2 == 0:
        with torch.no_grad():
            for k, t in T.items():
                t.lerp_(W[k], 0.01)
    steps[0] += 1
    return new_prio


PC = cfg["planner"]
prev_mean = [None]


@torch.no_grad()
def value(z, actions, eps, ij, lam):
    n = actions.shape[1]
    z = z.expand(n, -1)
    g, disc = 0, 1.0
    for t in range(actions.shape[0]):
        a = actions[t]
        step = reward(z, a)
        if lam > 0:
            step = step - lam * torch.stack(qs(W, z, a)).std(0)
        g = g + disc * step
        z = dynamics(z, a)
        disc *= gamma
    a = torch.clamp(pi(z) + torch.clamp(PC["min_std"] * eps, -0.3, 0.3), -1 + 1e-6, 1 - 1e-6)
    q = torch.stack(qs(W, z, a))
    term = torch.min(q[ij[0]], q[ij[1]])
    if lam > 0:
        term = term - lam * q.std(0)
    return g + disc * term


@torch.no_grad()
def plan(z, t0=True):
    h, S, NP, E = PC["horizon"], PC["samples"], PC["pi_trajectories"], PC["elites"]
    A = cfg["action_dim"]
    zp = z.expand(NP, -1)
    pis = []
    for _ in range(h):
        a = torch.clamp(pi(zp) + torch.clamp(PC["min_std"] * torch.randn(NP, A, device=dev), -0.3, 0.3), -1 + 1e-6, 1 - 1e-6)
        zp = dynamics(zp, a)
        pis.append(a)
    pis = torch.stack(pis)
    mean = torch.zeros(h, A, device=dev)
    if not t0 and prev_mean[0] is not None:
        mean[:-1] = prev_mean[0][1:]
    std = torch.full((h, A), PC["max_std"], device=dev)
    for _ in range(PC["iterations"]):
        acts = torch.clamp(mean.unsqueeze(1) + std.unsqueeze(1) * torch.randn(h, S, A, device=dev), -1, 1)
        acts = torch.cat([acts, pis], 1)
        g = value(z, acts, torch.randn(acts.shape[1], A, device=dev), pair(), PC["lambda"]).nan_to_num_(0)
        eg, idx = torch.topk(g.squeeze(1), E, dim=0)
        ea = acts[:, idx]
        s = torch.exp(PC["temperature"] * (eg - eg.max()))
        s = s / s.sum()
        w = s.view(1, -1, 1)
        nm = (w * ea).sum(1) / (s.sum() + 1e-9)
        ns = torch.sqrt((w * (ea - nm.unsqueeze(1)) ** 2).sum(1) / (s.sum() + 1e-9)).clamp(PC["min_std"], PC["max_std"])
        mean = PC["momentum"] * mean + (1 - PC["momentum"]) * nm
        std = ns
    pick = torch.multinomial(s.cpu(), 1).item()
    prev_mean[0] = mean
    return ea[0, pick].clamp(-1, 1).cpu()


def timed(f, n, warm=3):
    for _ in range(warm):
        f()
    out = []
    for _ in range(n):
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t = time.perf_counter()
        f()
        if dev.type == "cuda":
            torch.cuda.synchronize()
        out.append((time.perf_counter() - t) * 1e3)
    return statistics.median(out)


iters = cfg["iters"]
upd = timed(update, iters + iters % 2)  # an even count, so the EMA steps count fairly
with torch.no_grad():
    z0 = encode(W, [B[f"plan_image{i}"] for i in range(cams)], B.get("plan_state"))
pl = timed(lambda: plan(z0), iters)
print(json.dumps({"update_ms": upd, "plan_ms": pl, "torch": torch.__version__, "threads": torch.get_num_threads()}))
