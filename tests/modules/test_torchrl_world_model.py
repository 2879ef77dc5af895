from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import OneHot
from torchrl.modules import WorldModel

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.baselines import CSWMConfig, make_cswm_world_model


def _frames(b: int, size: int = 16) -> torch.Tensor:
    return torch.randint(0, 256, (b, 3, size, size), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))


def test_as_torchrl_encodes_steps_and_decodes_as_the_model_does():
    """TorchRL's WorldModel view shares the model's modules: encode gives the same tokens and
    slots, step the same next tokens, slots and reward, decode the same frames."""
    torch.manual_seed(0)
    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6)).eval()
    tw = wm.as_torchrl()
    assert isinstance(tw, WorldModel) and {id(p) for p in tw.parameters()} <= {id(p) for p in wm.parameters()}
    frames, action = _frames(2), torch.eye(6)[[1, 4]]
    with wm.fixed_slot_init(0):
        ours = wm.encode(TensorDict(pixels=frames, batch_size=[2]))
        theirs = tw.encode(TensorDict(pixels=frames, batch_size=[2]))
    for key in ("tokens", "slots", "slot_attention"):
        assert torch.equal(ours[key], theirs[key]), key
    with wm.fixed_slot_init(1):
        stepped = tw.step(theirs.clone().set("action", action))
    with wm.fixed_slot_init(1):
        expected = wm.step(ours["slots"], action)
    for key in ("tokens", "slots", "reward"):
        assert torch.equal(stepped["next", key], expected[key]), key
    assert torch.equal(tw.decode(theirs)["reconstruction"], wm.decode(ours["tokens"]))
    with pytest.raises(RuntimeError, match="requires a decoder"):
        wm.as_torchrl(decoder=False).decode(theirs)


def test_cswm_as_torchrl_has_no_decoder():
    cswm = make_cswm_world_model(CSWMConfig.tiny(), OneHot(20)).eval()
    tw = cswm.as_torchrl()
    frames = torch.rand(2, 3, cswm.config.image_size, cswm.config.image_size)
    td = tw.encode(TensorDict(pixels=frames, batch_size=[2]))
    assert torch.equal(td["slots"], cswm.encode_pixels(frames)[1])
    action = torch.eye(20)[[3, 7]]
    out = tw.step(td.set("action", action))
    assert torch.equal(out["next", "slots"], cswm.step(td["slots"], action)["slots"])
    with pytest.raises(ValueError, match="has no decoder .* pass decoder=False"):
        cswm.as_torchrl(decoder=True)
