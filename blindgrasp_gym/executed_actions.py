"""Training on the executed action when the safety filter is in the loop.

With the chapter-6 filter between the policy and the hand, the torque the hand applies, u*, is
not the one the policy proposed. An RL transition (o, a, r, o') then pairs the reward and next
observation of u* with the proposed a. Two choices, set by ``TrainConfig.train_on``:

* ``"executed"`` (default): the transition stores a* — u* mapped back into the policy's action
  space by the action wrapper that made u from a (``info["executed_action"]``, clipped to
  [−1, 1] when the residual range cannot express u*). For SAC/TD3 the replay buffer holds a*
  (:func:`executed_action_algorithm`); for PPO the rollout buffer holds a* and its log-probability
  under the policy that collected the rollout, so the likelihood ratio stays consistent
  (:class:`ExecutedActionRolloutBuffer`).
* ``"proposed"``: SB3's default, the sampled action a. Add ``correction_penalty`` to make the
  policy learn to need the filter less.

Without the filter the two are the same and nothing is relabelled.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["EXECUTED_ACTION_KEY", "executed_actions", "executed_action_algorithm",
           "ExecutedActionRolloutBuffer", "ExecutedActionCallback"]

EXECUTED_ACTION_KEY = "executed_action"


def executed_actions(infos: list[dict[str, Any]], like: np.ndarray) -> np.ndarray | None:
    """The executed actions of one vectorised step, (n_envs, m) in the policy's action space,
    or None when no env reports one (no filter in the loop)."""
    rows = [info.get(EXECUTED_ACTION_KEY) for info in infos]
    if all(r is None for r in rows):
        return None
    out = np.array(like, dtype=np.float32, copy=True).reshape(len(infos), -1)
    for k, r in enumerate(rows):
        if r is not None:
            out[k] = r
    return out


def executed_action_algorithm(cls):
    """A subclass of the off-policy SB3 algorithm ``cls`` (SAC, TD3) whose replay buffer stores
    the executed action instead of the proposed one."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    if not issubclass(cls, OffPolicyAlgorithm):
        raise TypeError(f"{cls.__name__} is not an off-policy algorithm")

    class Executed(cls):
        def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos):
            ex = executed_actions(infos, buffer_action)
            if ex is not None:
                buffer_action = ex.astype(buffer_action.dtype).reshape(buffer_action.shape)
            super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    Executed.__name__ = Executed.__qualname__ = f"Executed{cls.__name__}"
    return Executed


def _rollout_buffer_base():
    from stable_baselines3.common.buffers import RolloutBuffer

    return RolloutBuffer


class ExecutedActionRolloutBuffer(_rollout_buffer_base()):
    """PPO's rollout buffer, storing the executed action and its log-probability under the
    collecting policy. The training callback sets :attr:`pending` from the step's infos (SB3
    calls the callback between ``env.step`` and ``rollout_buffer.add``) and :attr:`policy` once
    the model exists; at the end of the rollout it calls :meth:`relabel_log_probs`, which
    evaluates the log-probabilities of all relabelled entries in one batched forward pass (the
    policy does not change while a rollout is collected; PPO uses them only in its update)."""

    policy = None
    pending: np.ndarray | None = None
    relabelled = 0

    def reset(self) -> None:
        super().reset()
        self._relabel = np.zeros((self.buffer_size, self.n_envs), dtype=bool)

    def add(self, obs, action, reward, episode_start, value, log_prob) -> None:
        if self.pending is not None and self.policy is not None:
            action = self.pending.reshape(np.shape(action)).astype(np.float32)
            self._relabel[self.pos] = True
            self.relabelled += len(action)
        self.pending = None
        super().add(obs, action, reward, episode_start, value, log_prob)

    def relabel_log_probs(self) -> None:
        """log π(a* | o) of the collecting policy for every relabelled entry (batched)."""
        mask = getattr(self, "_relabel", None)
        if self.policy is None or mask is None or not mask.any():
            return
        import torch as th

        with th.no_grad():
            obs_t = th.as_tensor(self.observations[mask], device=self.policy.device)
            act_t = th.as_tensor(self.actions[mask], device=self.policy.device)
            logp = self.policy.get_distribution(obs_t).log_prob(act_t)
        self.log_probs[mask] = logp.cpu().numpy().reshape(-1)
        mask[:] = False


def _base_callback():
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


class ExecutedActionCallback(_base_callback()):
    """Hands each step's executed actions to an :class:`ExecutedActionRolloutBuffer` (PPO) and
    links the buffer to the policy."""

    def _on_training_start(self) -> None:
        buf = self.model.rollout_buffer
        if not isinstance(buf, ExecutedActionRolloutBuffer):
            raise TypeError("ExecutedActionCallback needs rollout_buffer_class="
                            "ExecutedActionRolloutBuffer")
        buf.policy = self.model.policy

    def _on_step(self) -> bool:
        self.model.rollout_buffer.pending = executed_actions(self.locals["infos"],
                                                             self.locals["actions"])
        return True

    def _on_rollout_end(self) -> None:
        self.model.rollout_buffer.relabel_log_probs()
