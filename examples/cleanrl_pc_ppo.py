"""PC-PPO in one file, CleanRL style: PPO for continuous actions plus the proximity constraint of the paper.

    python examples/cleanrl_pc_ppo.py --env-id Hopper-v5 --total-timesteps 1000000
    tensorboard --logdir runs

The constraint is the lines marked ``# PC``: build it (``proxrl.torch.constraint``), add its penalty
``k * d(sg f(theta~), f(theta))`` to the minibatch loss, move the anchor after each optimizer step and
k after each rollout. ``--prox-k 0`` is plain PPO. Everything else is an ordinary PPO loop: GAE,
clipped surrogate, clipped value loss, Adam with gradient clipping, a linearly annealed step size,
observation and reward normalisation.
"""

from __future__ import annotations

import os
import random
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
import tyro
from torch import nn
from torch.distributions import Normal
from torch.utils.tensorboard import SummaryWriter

import proxrl.torch as pxt


@dataclass
class Args:
    exp_name: str = os.path.basename(__file__).removesuffix(".py")
    """the name of this experiment"""
    seed: int = 1
    """seed of the experiment"""
    torch_deterministic: bool = True
    """torch.backends.cudnn.deterministic"""
    cuda: bool = False
    """use CUDA if available"""
    threads: int = 1
    """torch threads (1 is fastest for these small networks)"""
    run_dir: str = "runs"
    """TensorBoard events go to run_dir/<run name>"""

    env_id: str = "Hopper-v5"
    """the Gymnasium environment (a Box action space)"""
    total_timesteps: int = 1_000_000
    """total environment steps"""
    learning_rate: float = 3e-4
    """Adam step size"""
    num_envs: int = 1
    """parallel environments"""
    num_steps: int = 2048
    """steps per environment per rollout"""
    anneal_lr: bool = True
    """anneal the step size linearly to 0"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    num_minibatches: int = 32
    """minibatches per epoch"""
    update_epochs: int = 10
    """epochs per rollout"""
    norm_adv: bool = True
    """normalise advantages per minibatch"""
    clip_coef: float = 0.2
    """surrogate clipping epsilon"""
    clip_vloss: bool = True
    """clip the value loss around the old values"""
    ent_coef: float = 0.0
    """entropy bonus coefficient"""
    vf_coef: float = 0.5
    """value loss coefficient"""
    max_grad_norm: float = 0.5
    """global gradient-norm clip"""
    target_kl: float | None = None
    """stop an update early when the approximate KL exceeds it"""

    # PC: the proximity constraint k * d(f(theta~), f(theta))
    prox_statistic: str = "entropy"
    """f: entropy, mean_action, log_std, std, distribution, value, value_variance, marginal_action_entropy"""
    prox_distance: str = "squared"
    """d: squared, absolute, huber, inverse_huber, kl (with the distribution statistic)"""
    prox_decay: float = 0.99
    """EMA decay of the anchor theta~"""
    prox_k: float = 0.01
    """k (the paper: 0.01; 0 is plain PPO)"""


def make_env(env_id: str, gamma: float):
    def thunk():
        env = gym.make(env_id)
        env = gym.wrappers.FlattenObservation(env)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env = gym.wrappers.ClipAction(env)
        env = gym.wrappers.NormalizeObservation(env)
        env = gym.wrappers.TransformObservation(env, lambda o: np.clip(o, -10, 10), env.observation_space)
        env = gym.wrappers.NormalizeReward(env, gamma=gamma)
        env = gym.wrappers.TransformReward(env, lambda r: float(np.clip(r, -10, 10)))
        return env

    return thunk


def layer(linear: nn.Linear, gain: float = np.sqrt(2), bias: float = 0.0) -> nn.Linear:
    nn.init.orthogonal_(linear.weight, gain)
    nn.init.constant_(linear.bias, bias)
    return linear


class Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int) -> None:
        super().__init__()
        self.critic = nn.Sequential(
            layer(nn.Linear(obs_dim, 64)), nn.Tanh(), layer(nn.Linear(64, 64)), nn.Tanh(), layer(nn.Linear(64, 1), 1.0)
        )
        self.actor_mean = nn.Sequential(
            layer(nn.Linear(obs_dim, 64)),
            nn.Tanh(),
            layer(nn.Linear(64, 64)),
            nn.Tanh(),
            layer(nn.Linear(64, act_dim), 0.01),
        )
        self.actor_logstd = nn.Parameter(torch.zeros(1, act_dim))

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x).flatten()

    def dist(self, x: torch.Tensor) -> Normal:
        mean = self.actor_mean(x)
        return Normal(mean, self.actor_logstd.expand_as(mean).exp())


def policy_fn(agent: Agent, obs: torch.Tensor) -> pxt.PolicyOutput:  # PC: what the statistics see
    mean = agent.actor_mean(obs)
    return pxt.PolicyOutput(mean=mean, log_std=agent.actor_logstd.expand_as(mean), value=agent.value(obs))


def main(args: Args) -> None:
    batch_size = args.num_envs * args.num_steps
    minibatch_size = batch_size // args.num_minibatches
    num_iterations = args.total_timesteps // batch_size
    run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
    writer = SummaryWriter(os.path.join(args.run_dir, run_name))
    writer.add_text(
        "hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in vars(args).items())
    )

    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    torch.set_num_threads(args.threads)
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")

    envs = gym.vector.SyncVectorEnv(
        [make_env(args.env_id, args.gamma) for _ in range(args.num_envs)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )
    assert isinstance(envs.single_action_space, gym.spaces.Box), "continuous actions only"
    obs_dim = int(np.prod(envs.single_observation_space.shape))
    act_dim = int(np.prod(envs.single_action_space.shape))
    agent = Agent(obs_dim, act_dim).to(device)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    obs = torch.zeros((args.num_steps, args.num_envs, obs_dim), device=device)
    actions = torch.zeros((args.num_steps, args.num_envs, act_dim), device=device)
    logprobs = torch.zeros((args.num_steps, args.num_envs), device=device)
    rewards = torch.zeros((args.num_steps, args.num_envs), device=device)
    dones = torch.zeros((args.num_steps, args.num_envs), device=device)
    values = torch.zeros((args.num_steps, args.num_envs), device=device)

    global_step = 0
    start_time = time.time()
    next_obs_np, _ = envs.reset(seed=args.seed)
    next_obs = torch.tensor(next_obs_np, dtype=torch.float32, device=device)
    next_done = torch.zeros(args.num_envs, device=device)

    # PC: the constraint k * d(sg f(theta~), f(theta)) and its state (anchor theta~_0 = theta_0, k_0)
    con = pxt.constraint(args.prox_statistic, args.prox_distance, pxt.anchors.ema(args.prox_decay), k=args.prox_k)
    cstate = con.init(agent, policy_fn, next_obs)

    for iteration in range(1, num_iterations + 1):
        if args.anneal_lr:
            optimizer.param_groups[0]["lr"] = (1.0 - (iteration - 1.0) / num_iterations) * args.learning_rate

        for step in range(args.num_steps):
            global_step += args.num_envs
            obs[step] = next_obs
            dones[step] = next_done
            with torch.no_grad():
                d = agent.dist(next_obs)
                action = d.sample()
                logprobs[step] = d.log_prob(action).sum(-1)
                values[step] = agent.value(next_obs)
            actions[step] = action
            next_obs_np, reward, term, trunc, infos = envs.step(action.cpu().numpy())
            rewards[step] = torch.as_tensor(reward, dtype=torch.float32, device=device)
            # time limits: bootstrap from the final observation's value (SAME_STEP autoreset hands it over)
            if "final_obs" in infos:
                for i in np.flatnonzero(infos["_final_obs"] & trunc & ~term):
                    final = torch.tensor(infos["final_obs"][i], dtype=torch.float32, device=device)
                    with torch.no_grad():
                        rewards[step, i] += args.gamma * agent.value(final[None])[0]
                fi = infos.get("final_info", {})
                for i in np.flatnonzero(fi.get("_episode", [])):
                    writer.add_scalar("charts/episodic_return", fi["episode"]["r"][i], global_step)
                    writer.add_scalar("charts/episodic_length", fi["episode"]["l"][i], global_step)
            next_obs = torch.tensor(next_obs_np, dtype=torch.float32, device=device)
            next_done = torch.as_tensor(np.logical_or(term, trunc), dtype=torch.float32, device=device)

        # GAE(lambda)
        with torch.no_grad():
            next_value = agent.value(next_obs)
            advantages = torch.zeros_like(rewards)
            lastgaelam = torch.zeros(args.num_envs, device=device)
            for t in reversed(range(args.num_steps)):
                nonterminal = 1.0 - (next_done if t == args.num_steps - 1 else dones[t + 1])
                nextvalues = next_value if t == args.num_steps - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * nextvalues * nonterminal - values[t]
                lastgaelam = delta + args.gamma * args.gae_lambda * nonterminal * lastgaelam
                advantages[t] = lastgaelam
            returns = advantages + values

        b_obs = obs.reshape(-1, obs_dim)
        b_actions = actions.reshape(-1, act_dim)
        b_logprobs, b_advantages = logprobs.reshape(-1), advantages.reshape(-1)
        b_returns, b_values = returns.reshape(-1), values.reshape(-1)

        clipfracs, distances = [], []
        b_inds = np.arange(batch_size)
        for _epoch in range(args.update_epochs):
            np.random.shuffle(b_inds)
            for start in range(0, batch_size, minibatch_size):
                mb = b_inds[start : start + minibatch_size]
                d = agent.dist(b_obs[mb])
                newlogprob = d.log_prob(b_actions[mb]).sum(-1)
                entropy = d.entropy().sum(-1)
                newvalue = agent.value(b_obs[mb])
                logratio = newlogprob - b_logprobs[mb]
                ratio = logratio.exp()
                with torch.no_grad():
                    approx_kl = ((ratio - 1) - logratio).mean()
                    clipfracs.append(((ratio - 1.0).abs() > args.clip_coef).float().mean().item())

                mb_adv = b_advantages[mb]
                if args.norm_adv:
                    mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(
                    -mb_adv * ratio, -mb_adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)
                ).mean()
                if args.clip_vloss:
                    v_clipped = b_values[mb] + (newvalue - b_values[mb]).clamp(-args.clip_coef, args.clip_coef)
                    v_loss = 0.5 * torch.max((newvalue - b_returns[mb]) ** 2, (v_clipped - b_returns[mb]) ** 2).mean()
                else:
                    v_loss = 0.5 * ((newvalue - b_returns[mb]) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + v_loss * args.vf_coef

                penalty, aux = con.penalty(cstate, agent, policy_fn, b_obs[mb])  # PC: k * d(sg f(theta~), f(theta))
                loss = loss + penalty  # PC

                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
                cstate = con.update_anchor(cstate, agent, aux)  # PC: theta~ <- decay theta~ + (1 - decay) theta
                distances.append(aux.distance.item())  # PC

            if args.target_kl is not None and approx_kl > args.target_kl:
                break
        cstate = con.update_magnitude(cstate, float(np.mean(distances)))  # PC: k's schedule, once per rollout

        y_pred, y_true = b_values.cpu().numpy(), b_returns.cpu().numpy()
        var_y = np.var(y_true)
        explained_var = np.nan if var_y == 0 else 1 - np.var(y_true - y_pred) / var_y
        writer.add_scalar("charts/learning_rate", optimizer.param_groups[0]["lr"], global_step)
        writer.add_scalar("losses/value_loss", v_loss.item(), global_step)
        writer.add_scalar("losses/policy_loss", pg_loss.item(), global_step)
        writer.add_scalar("losses/entropy", entropy.mean().item(), global_step)
        writer.add_scalar("losses/approx_kl", approx_kl.item(), global_step)
        writer.add_scalar("losses/clipfrac", np.mean(clipfracs), global_step)
        writer.add_scalar("losses/explained_variance", explained_var, global_step)
        for key, value in con.metrics(aux).items():  # PC: proximity/<name>/statistic|anchor|distance|penalty|k
            writer.add_scalar(key, value.item(), global_step)
        sps = int(global_step / (time.time() - start_time))
        writer.add_scalar("charts/SPS", sps, global_step)
        print(f"iteration {iteration}/{num_iterations} step {global_step} SPS {sps}")

    envs.close()
    writer.close()


if __name__ == "__main__":
    main(tyro.cli(Args))
