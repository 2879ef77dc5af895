from __future__ import annotations

import pytest

from torchrl_compas.baselines import CSWMConfig


def test_presets_follow_cswm():
    shapes, pong, tri = CSWMConfig.shapes(), CSWMConfig.pong(), CSWMConfig.trifinger()
    assert (shapes.encoder, shapes.num_objects, shapes.embedding_dim, shapes.action_binding) == (
        "small",
        5,
        2,
        "per_object",
    )
    assert (pong.encoder, pong.num_objects, pong.embedding_dim, pong.action_binding) == ("medium", 3, 4, "copy")
    assert (tri.image_size, tri.encoder, tri.num_objects) == (96, "medium", 6)
    assert shapes.hidden_dim == pong.hidden_dim == 512 and shapes.sigma == 0.5 and shapes.hinge == 1.0
    assert CSWMConfig.from_dict(pong.to_dict()) == pong


def test_feature_map_sides():
    assert CSWMConfig.shapes().feature_size == 5
    assert CSWMConfig.pong().feature_size == 12  # (64 - 5) // 5 + 1
    assert CSWMConfig(encoder="large", image_size=32).feature_size == 32


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(encoder="huge"), r"encoder must be one of \('small', 'medium', 'large'\); got 'huge'"),
        (dict(action_attention="both"), r"action_attention must be one of"),
        (dict(action_binding="split"), r"action_binding must be one of"),
        (dict(num_objects=0), r"num_objects must be >= 1; got 0"),
        (dict(hidden_dim=8), r"hidden_dim must be >= 16"),
        (dict(sigma=0.0), r"sigma must be > 0"),
    ],
)
def test_bad_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CSWMConfig(**kwargs)
