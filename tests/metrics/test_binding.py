"""Binding metrics: known answers, and agreement with scikit-learn's ARI."""

from __future__ import annotations

import pytest
import torch
from sklearn.metrics import adjusted_rand_score

from torchrl_compas.metrics.binding import binding_metrics, mean_best_overlap, own_slots, segment, summarize
from torchrl_compas.metrics.pixels import fg_ari


def _scene() -> torch.Tensor:
    """``[1, 8, 8]``: background, and three objects in three 4x4 quadrants (one is background)."""
    labels = torch.zeros(1, 8, 8, dtype=torch.long)
    labels[0, :4, :4], labels[0, :4, 4:], labels[0, 4:, :4] = 1, 2, 3
    return labels


def _masks_from_cells(cells: torch.Tensor, k: int) -> torch.Tensor:
    """``[B, g, g]`` slot per cell -> one-hot masks ``[B, K, g * g]``."""
    return torch.nn.functional.one_hot(cells.flatten(1), k).transpose(1, 2).float()


def test_a_perfect_segmentation_scores_one_and_one_slot_for_everything_scores_zero():
    labels = _scene()
    perfect = _masks_from_cells(torch.tensor([[[1, 2], [3, 0]]]), 4)  # a 2x2 grid of 4x4 cells
    out = binding_metrics(perfect, labels)
    assert out["fg_ari"].item() == pytest.approx(1.0)
    assert out["mbo"].item() == pytest.approx(1.0)
    assert out["all_own"].item() == 1.0 and out["own"][0, 1:].all()
    one = _masks_from_cells(torch.zeros(1, 2, 2, dtype=torch.long), 4)
    out = binding_metrics(one, labels)
    assert out["fg_ari"].item() == pytest.approx(0.0)
    assert out["all_own"].item() == 0.0 and not out["own"].any()
    assert out["mbo"].item() == pytest.approx(16 / 64)  # each object's IoU with the whole frame


def test_slot_ids_do_not_matter():
    labels = _scene()
    cells = torch.tensor([[[1, 2], [3, 0]]])
    a = binding_metrics(_masks_from_cells(cells, 4), labels)
    b = binding_metrics(_masks_from_cells((cells + 2) % 4, 4), labels)
    for key in ("fg_ari", "mbo", "all_own"):
        assert torch.equal(a[key], b[key])


def test_fg_ari_agrees_with_scikit_learn_on_random_label_maps():
    g = torch.Generator().manual_seed(0)
    labels = torch.randint(0, 5, (6, 12, 12), generator=g)
    segments = torch.randint(0, 4, (6, 12, 12), generator=g)
    ours = fg_ari(labels, segments)
    for i in range(6):
        fg = labels[i] > 0
        ref = adjusted_rand_score(labels[i][fg].numpy(), segments[i][fg].numpy())
        assert ours[i].item() == pytest.approx(ref, abs=1e-5)


def test_mbo_is_the_mean_over_objects_of_the_best_iou():
    labels = torch.tensor([[[1, 1, 2, 2]]])
    segments = torch.tensor([[[0, 0, 0, 1]]])
    # object 1: IoU 2/3 with segment 0; object 2: 1/2 with segment 1 (1/3 with segment 0)
    assert mean_best_overlap(labels, segments, background=3).item() == pytest.approx((2 / 3 + 1 / 2) / 2)


def test_an_object_sharing_its_slot_with_the_background_or_another_object_does_not_own_it():
    labels = torch.tensor([[[0, 0, 0, 1, 2, 3]]])
    segments = torch.tensor([[[0, 0, 0, 0, 1, 1]]])  # 1 in the background's slot, 2 and 3 together
    assert own_slots(labels, segments).tolist() == [[False, False, False, False]]
    segments = torch.tensor([[[0, 0, 0, 1, 2, 3]]])
    assert own_slots(labels, segments).tolist() == [[False, True, True, True]]


def test_segment_upsamples_the_argmax_slot_of_each_cell():
    masks = torch.zeros(1, 3, 4)
    masks[0, 2, 0] = masks[0, 1, 1] = masks[0, 0, 2] = masks[0, 2, 3] = 1.0
    assert segment(masks, 4)[0].tolist() == [[2, 2, 1, 1], [2, 2, 1, 1], [0, 0, 2, 2], [0, 0, 2, 2]]
    with pytest.raises(ValueError, match="square grid"):
        segment(torch.zeros(1, 3, 5), 10)


def test_summary_counts_each_object_only_in_the_frames_where_it_is_visible():
    labels = torch.stack([_scene()[0], torch.zeros(8, 8, dtype=torch.long)])
    labels[1, :4, :4] = 1  # frame 1 shows object 1 only
    cells = torch.tensor([[[1, 2], [3, 0]], [[0, 0], [0, 0]]])  # frame 1: one slot for everything
    per_frame = binding_metrics(_masks_from_cells(cells, 4), labels)
    out = summarize([per_frame], {1: "a", 2: "b", 3: "c"})
    assert out["own_slot_share"] == pytest.approx(0.5)
    assert out["own_slot_by_object"] == {"a": 0.5, "b": 1.0, "c": 1.0}
