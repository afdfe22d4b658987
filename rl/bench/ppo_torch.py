"""PyTorch reference for `pdwlab bench ppo`: the same PPO update, same shapes.

One update = 5 epochs x 4 minibatches over 1024 envs x 24 steps of synthetic
data (obs 480, critic obs 495, 29 actions), Adam, clipped surrogate (0.2),
clipped value loss (coefficient 1.0), entropy (0.01), gradient-norm clipping
1.0, as rsl_rl's PPO does it. Networks as appendix app:arch: MLP [512, 256,
128] ELU, or LSTM(256) then MLP [256, 128] (rsl_rl runs nn.LSTM over whole
24-step trajectories, 256 trajectories per minibatch).

    python3 -m venv /tmp/tv && /tmp/tv/bin/pip install torch
    /tmp/tv/bin/python rl/bench/ppo_torch.py --policy mlp --threads 1

Prints one JSON line {"policy", "transitions", "update_seconds", "threads",
"torch"}: the median over --repeats updates. Not run in CI (it needs torch);
it exists so that the ratio in the issue-3 notes can be re-measured on the
machine at hand.
"""

import argparse
import json
import math
import statistics
import time

import torch
from torch import nn


def mlp(inp, hidden, out):
    layers = []
    for h in hidden:
        layers += [nn.Linear(inp, h), nn.ELU()]
        inp = h
    layers.append(nn.Linear(inp, out))
    return nn.Sequential(*layers)


class Recurrent(nn.Module):
    def __init__(self, inp, out):
        super().__init__()
        self.lstm = nn.LSTM(inp, 256)
        self.head = mlp(256, [256, 128], out)

    def forward(self, x, state):
        y, _ = self.lstm(x, state)  # x [T, B, in]
        return self.head(y.reshape(-1, y.shape[-1]))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--policy", choices=["mlp", "lstm"], required=True)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--envs", type=int, default=1024)
    p.add_argument("--steps", type=int, default=24)
    p.add_argument("--obs", type=int, default=480)
    p.add_argument("--critic-obs", type=int, default=495)
    p.add_argument("--actions", type=int, default=29)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    n, t = a.envs, a.steps
    if a.policy == "mlp":
        actor = mlp(a.obs, [512, 256, 128], a.actions)
        critic = mlp(a.critic_obs, [512, 256, 128], 1)
    else:
        actor = Recurrent(a.obs, a.actions)
        critic = Recurrent(a.critic_obs, 1)
    log_std = nn.Parameter(torch.zeros(a.actions))
    params = list(actor.parameters()) + list(critic.parameters()) + [log_std]
    opt = torch.optim.Adam(params, lr=1e-3)

    obs = torch.randn(t, n, a.obs)
    cobs = torch.randn(t, n, a.critic_obs)
    actions = torch.randn(t, n, a.actions)
    old_logp = torch.randn(t, n)
    adv = torch.randn(t, n)
    ret = torch.randn(t, n)
    old_v = torch.randn(t, n)
    h0 = torch.zeros(1, n, 256)

    def loss_of(mu, v, act, olp, ad, rt, ov):
        std = log_std.exp()
        logp = (-0.5 * ((act - mu) / std) ** 2).sum(-1) - log_std.sum() - 0.5 * a.actions * math.log(2 * math.pi)
        entropy = log_std.sum() + 0.5 * a.actions * (1 + math.log(2 * math.pi))
        ratio = (logp - olp).exp()
        surr = torch.max(-ad * ratio, -ad * ratio.clamp(0.8, 1.2)).mean()
        vc = ov + (v - ov).clamp(-0.2, 0.2)
        vl = torch.max((v - rt) ** 2, (vc - rt) ** 2).mean()
        return surr + 1.0 * vl - 0.01 * entropy

    times = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        for _ in range(5):
            if a.policy == "mlp":
                perm = torch.randperm(n * t)
                chunks = perm.chunk(4)
            else:
                chunks = torch.randperm(n).chunk(4)
            for idx in chunks:
                if a.policy == "mlp":
                    f = lambda x: x.reshape(n * t, *x.shape[2:])[idx]
                    mu = actor(f(obs))
                    v = critic(f(cobs)).squeeze(-1)
                    loss = loss_of(mu, v, f(actions), f(old_logp), f(adv), f(ret), f(old_v))
                else:
                    f = lambda x: x[:, idx].reshape(t * len(idx), *x.shape[2:])
                    s = (h0[:, idx], h0[:, idx])
                    mu = actor(obs[:, idx], s)
                    v = critic(cobs[:, idx], s).squeeze(-1)
                    loss = loss_of(mu, v, f(actions), f(old_logp), f(adv), f(ret), f(old_v))
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(params, 1.0)
                opt.step()
        times.append(time.perf_counter() - t0)
    print(json.dumps({
        "policy": a.policy,
        "transitions": n * t,
        "update_seconds": statistics.median(times),
        "threads": a.threads,
        "torch": torch.__version__,
    }))


if __name__ == "__main__":
    main()
