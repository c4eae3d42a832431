"""StackedMultiAgentMLP: TorchRL's MultiAgentMLP without vmap gives the same numbers."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.modules import MultiAgentMLP
from torchrl.modules.models.multiagent import VDNMixer
from torchrl.objectives import QMixerLoss

from uavtrack_rl.modules import StackedMultiAgentMLP, make_agents_action_spec, make_q_policies

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

A, U, OBS = 5, 100, 6
KWARGS = dict(n_agent_inputs=OBS, n_agent_outputs=U, n_agents=A, depth=2, num_cells=64)


def twins(**kwargs) -> tuple[MultiAgentMLP, StackedMultiAgentMLP]:
    """A MultiAgentMLP and a StackedMultiAgentMLP holding the same parameters."""
    torch.manual_seed(0)
    reference = MultiAgentMLP(**{**KWARGS, **kwargs})
    stacked = StackedMultiAgentMLP(**{**KWARGS, **kwargs})
    stacked.load_state_dict(reference.state_dict())
    return reference, stacked


@pytest.mark.parametrize("batch_shape", [(), (7,), (3, 4)])
def test_stacked_forward_equals_vmap_forward(batch_shape):
    reference, stacked = twins(centralized=False, share_params=False)
    assert stacked.stacked
    assert set(stacked.state_dict()) == set(reference.state_dict())
    obs = torch.randn(*batch_shape, A, OBS)
    out = stacked(obs)
    assert out.shape == (*batch_shape, A, U)
    torch.testing.assert_close(out, reference(obs), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("centralized, share_params", [(True, False), (False, True), (True, True)])
def test_other_layouts_fall_back_to_vmap(centralized, share_params):
    reference, stacked = twins(centralized=centralized, share_params=share_params)
    assert not stacked.stacked
    obs = torch.randn(7, A, OBS)
    torch.testing.assert_close(stacked(obs), reference(obs), rtol=0, atol=0)


def test_vdn_loss_and_gradients_are_unchanged():
    """QMixerLoss swaps online and target parameters into the network functionally: the stacked
    evaluation sees them exactly as MultiAgentMLP's vmap does (same loss, same gradients)."""
    reference, stacked = twins(centralized=False, share_params=False)
    spec = make_agents_action_spec(A, U)
    losses = []
    for mlp in (reference, stacked):
        net = TensorDictModule(mlp, in_keys=[("agents", "observation")], out_keys=[("agents", "action_value")])
        policy, _ = make_q_policies(net, spec)
        mixer = TensorDictModule(VDNMixer(n_agents=A, device="cpu"), in_keys=[("agents", "chosen_action_value")],
                                 out_keys=["chosen_action_value"])
        loss = QMixerLoss(policy, mixer, delay_value=True, action_space=spec["agents", "action"])
        loss.make_value_estimator(gamma=0.9)
        with torch.no_grad():  # a target network that differs from the online one
            loss.target_local_value_network_params.apply_(lambda p: p.mul_(0.5))
        losses.append(loss)
    torch.manual_seed(1)
    batch = 64
    mask = torch.ones(batch, A, U, dtype=torch.bool)
    mask[:, 1:, 25:] = False

    def agents():
        return TensorDict({"observation": torch.randn(batch, A, OBS), "action_mask": mask}, [batch, A])

    td = TensorDict({"agents": agents().update({"action": torch.randint(25, (batch, A))}),
                     "next": TensorDict({"agents": agents(), "reward": torch.randn(batch, 1),
                                         "done": torch.zeros(batch, 1, dtype=torch.bool),
                                         "terminated": torch.zeros(batch, 1, dtype=torch.bool)}, [batch])},
                    [batch])
    values = [loss(td.clone())["loss"] for loss in losses]
    torch.testing.assert_close(values[1], values[0], rtol=1e-6, atol=0)
    grads = []
    for loss, value in zip(losses, values):
        loss.zero_grad()
        value.backward()
        grads.append(torch.cat([p.grad.reshape(-1) for p in loss.local_value_network_params.values(True, True)]))
    torch.testing.assert_close(grads[1], grads[0], rtol=1e-5, atol=1e-7)
