"""An independent PyTorch eager computation of one update's losses (docs/learning-algorithm.md
§2), written from that description, on the weights and batch the Rust test saved. Prints the loss
terms and a few gradients as safetensors for the Rust side to compare.

Usage: reference_losses.py IN_DIR OUT.safetensors
IN_DIR holds model.safetensors, pi.safetensors, target.safetensors, batch.safetensors and
config.json (H, cameras, state, constants, the Q pairs).
"""
import json
import os
import struct
import sys
from functools import partial

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "../../python"))
import fowm_torch as M  # noqa: E402
from fowm_torch import encode, load  # noqa: E402


def save(path, tensors):
    header, blobs, off = {}, [], 0
    for k, t in tensors.items():
        # No numpy in the torch venv: the storage's bytes of a fresh contiguous copy.
        b = bytes(t.detach().to(torch.float32).contiguous().clone().untyped_storage())
        header[k] = {"dtype": "F32", "shape": list(t.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    h = json.dumps(header).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)) + h + b"".join(blobs))


d = sys.argv[1]
cfg = json.load(open(f"{d}/config.json"))
W = {k: v.requires_grad_(True) for k, v in load(f"{d}/model.safetensors").items()}
P = {k: v.requires_grad_(True) for k, v in load(f"{d}/pi.safetensors").items()}
T = load(f"{d}/target.safetensors")
B = load(f"{d}/batch.safetensors")


dynamics, reward, v = partial(M.dynamics, W), partial(M.reward, W), partial(M.v, W)
pi = partial(M.pi, P)


def qs(w, z, a):
    return M.qs(w, z, a, cfg["num_q"])


H, cams = cfg["horizon"], cfg["cameras"]
gamma, rho, tau = cfg["discount"], cfg["rho"], cfg["expectile"]
obs = [B[f"image{i}"] for i in range(cams)]
nxt = [B[f"next_image{i}"] for i in range(cams)]
state = B.get("state")
next_state = B.get("next_state")
action, rew, mask, done, weights = B["action"], B["reward"], B["mask"], B["done"], B["weights"]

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
        i, j = cfg["v_pairs"][t]
        tq = qs(T, z.detach(), a)
        v_target = torch.min(tq[i], tq[j])
    r_hat = reward(z, a)
    z = dynamics(z, a)
    cons = cons + wt * ((z - z_target[t]) ** 2).mean(-1, keepdim=True)
    rl = rl + wt * (r_hat - rew[t]) ** 2
    qv = qv + wt * ((q_all - y[t]) ** 2).sum(0)
    u = v_target - vz
    vv = vv + wt * torch.where(u > 0, tau, 1 - tau) * u ** 2
    prio = prio + (wt * (q_all - y[t]).abs().sum(0)).detach()
total = cfg["consistency_coef"] * cons + cfg["reward_coef"] * rl + cfg["value_coef"] * qv + cfg["value_coef"] * vv
objective = (weights.unsqueeze(-1) * total).mean() / H
objective.backward()

lat = torch.stack(latents)
pl = 0
for t in range(H):
    zt, a = lat[t], action[t]
    with torch.no_grad():
        i, j = cfg["pi_pairs"][t]
        tq = qs(T, zt, a)
        wgt = torch.clamp(torch.exp(cfg["awr_beta"] * (torch.min(tq[i], tq[j]) - v(zt))), max=100.0)
    log_pi = -0.5 * ((pi(zt) - a) ** 2).sum(-1, keepdim=True) - 0.5 * a.shape[-1] * torch.log(torch.tensor(2 * torch.pi))
    pl = pl + rho ** t * (wgt * log_pi).mean()
pl = -pl / H
pl.backward()

# Planner scores G (§3) for fixed sequences, terminal noise and pair, for each λ.
G = {}
with torch.no_grad():
    z0 = encode(W, [B["plan_image0"]], B["plan_state"])
    seqs, eps = B["plan_actions"], B["plan_eps"]
    n = seqs.shape[1]
    for lam in cfg["plan_lambdas"]:
        z = z0.expand(n, -1)
        g = torch.zeros(n, 1)
        for t in range(seqs.shape[0]):
            a = seqs[t]
            step = reward(z, a)
            if lam > 0:
                step = step - lam * torch.stack(qs(W, z, a)).std(0)
            g = g + gamma ** t * step
            z = dynamics(z, a)
        a = torch.clamp(pi(z) + torch.clamp(0.05 * eps, -0.3, 0.3), -1 + 1e-6, 1 - 1e-6)
        q = torch.stack(qs(W, z, a))
        i, j = cfg["plan_pair"]
        term = torch.min(q[i], q[j])
        if lam > 0:
            term = term - lam * q.std(0)
        G[f"plan:{lam}"] = g + gamma ** seqs.shape[0] * term

# TD-MPC's variant (the baseline and the no-in-sample ablation): Q regresses towards
# r + γ·min of two target Qs at (z′, π(z′)) with z′ the online encoding; no V term; the policy
# loss is −Σ_t ρ^t mean min(Q_i, Q_j)(z_t, π(z_t)) through the online Qs.
with torch.no_grad():
    zo = encode(W, nxt, next_state)
    z = encode(W, obs, state)
    qv2 = prio2 = cons2 = rl2 = 0
    for t in range(H):
        a = action[t]
        wt = rho ** t * m[t]
        i, j = cfg["v_pairs"][t]
        tq = qs(T, zo[t], pi(zo[t]))
        y2 = rew[t] + gamma * mask[t] * torch.min(tq[i], tq[j])
        q_all = torch.stack(qs(W, z, a))
        r_hat = reward(z, a)
        z = dynamics(z, a)
        cons2 = cons2 + wt * ((z - z_target[t]) ** 2).mean(-1, keepdim=True)
        rl2 = rl2 + wt * (r_hat - rew[t]) ** 2
        qv2 = qv2 + wt * ((q_all - y2) ** 2).sum(0)
        prio2 = prio2 + wt * (q_all - y2).abs().sum(0)
    total2 = cfg["consistency_coef"] * cons2 + cfg["reward_coef"] * rl2 + cfg["value_coef"] * qv2
    pl2 = 0
    for t in range(H):
        zt = lat[t]
        i, j = cfg["pi_pairs"][t]
        q = qs(W, zt, pi(zt))
        pl2 = pl2 - torch.min(q[i], q[j]).mean() * rho ** t

out = {"tdmpc:q_value": qv2, "tdmpc:total": total2, "tdmpc:priorities": prio2.squeeze(-1).clamp(max=1e4),
       "tdmpc:policy": pl2.reshape(1)}
out.update({"consistency": cons, "reward": rl, "q_value": qv, "v_value": vv, "total": total,
       "objective": objective.reshape(1), "priorities": prio.squeeze(-1).clamp(max=1e4), "policy": pl.reshape(1)})
out.update(G)
for name in cfg["grads"]:
    src = P if name.startswith("pi.") else W
    out["grad:" + name] = src[name].grad
save(sys.argv[2], out)
print("ok")
