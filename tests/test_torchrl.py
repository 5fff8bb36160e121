"""A real client builds the envs: TorchRL's ``GymEnv`` (which passes ``frameskip=`` and drops it
only on Python's standard "unexpected keyword argument" TypeError) and its spec check."""

import pytest
import torchrl.envs as torchrl_envs  # the [test] extra installs it


@pytest.mark.parametrize("env_id", ["BlindGrasp/HandModel1-SetPoint-v0",
                                    "BlindGrasp/Allegro-SetPoint-v1"])
def test_torchrl_gymenv_builds_and_passes_check_env_specs(env_id):
    import blindgrasp_gym  # noqa: F401  (registers the ids)
    from torchrl.envs.utils import check_env_specs

    env = torchrl_envs.GymEnv(env_id, horizon_s=0.05)
    check_env_specs(env)
    td = env.rollout(4)
    assert td.batch_size[0] >= 1
    assert td["observation"].shape[-1] == env.observation_spec["observation"].shape[-1]
    env.close()
