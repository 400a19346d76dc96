"""Query-class fusion against brute-force loops, and its point: one segment per query."""

from types import SimpleNamespace

import torch

from psplat.predict.fusion import panoptic_fusion, per_frame_unique_ids, query_class_fusion, query_classes


class _Sem:
    """A semantic head whose decoder is the identity: sem_feat are the class logits (classes 1..C-1)."""

    decoder = staticmethod(lambda f: f)


class _Ins:
    def __init__(self, l_ins):
        self.l_ins = l_ins

    def gaussian_instance_labels(self, means, feat):
        return self.l_ins


def test_query_classes_is_the_opacity_weighted_thing_vote():
    torch.manual_seed(0)
    n, q, c = 30, 4, 5  # classes 1..5; things are 2 and 4
    logits = torch.randn(n, c)
    l_ins = torch.softmax(torch.randn(n, q), -1)
    opac = torch.rand(n)
    thing_ids = torch.tensor([2, 4])
    got = query_classes(_Sem(), _Ins(l_ins), {"sem_feat": logits, "ins_feat": None},
                        SimpleNamespace(means=None, opacities=opac), thing_ids)
    l_sem = torch.softmax(logits, -1)
    for k in range(q):  # brute force: Σ_g o_g l_ins(g)[k] l_sem(g)[cls], over thing classes only
        votes = {cls: sum(float(opac[g] * l_ins[g, k] * l_sem[g, cls - 1]) for g in range(n)) for cls in (2, 4)}
        assert int(got[k]) == max(votes, key=votes.get)


def test_query_class_fusion_per_pixel_by_hand():
    torch.manual_seed(1)
    h, w, q = 5, 6, 3
    semantic = torch.randint(1, 5, (h, w))
    probs = torch.rand(h, w, q)
    q_class = torch.tensor([2, 4, 2])
    thing_ids = torch.tensor([2, 4])
    sem, ins = query_class_fusion(semantic, probs, q_class, thing_ids)
    for y in range(h):
        for x in range(w):
            k = int(probs[y, x].argmax())
            if int(semantic[y, x]) in (2, 4):
                assert (int(sem[y, x]), int(ins[y, x])) == (int(q_class[k]), k + 1)
            else:
                assert (int(sem[y, x]), int(ins[y, x])) == (int(semantic[y, x]), 0)


def test_a_query_straddling_two_thing_classes_is_one_segment():
    """Pixel fusion splits query 1 into (chair, 1) and (table, 1); query-class fusion keeps one."""
    chair, table, wall = 2, 3, 1
    semantic = torch.tensor([[chair, chair, table, wall]])
    probs = torch.tensor([[[0.9, 0.1], [0.8, 0.2], [0.7, 0.3], [0.5, 0.5]]])
    things = torch.tensor([chair, table])
    s_pix, i_pix = panoptic_fusion(semantic, probs.argmax(-1) + 1, things)
    s_q, i_q = query_class_fusion(semantic, probs, torch.tensor([chair, table]), things)
    assert len({(int(s), int(i)) for s, i in zip(s_pix[0, :3], i_pix[0, :3])}) == 2
    assert {(int(s), int(i)) for s, i in zip(s_q[0, :3], i_q[0, :3])} == {(chair, 1)}
    assert int(i_q[0, 3]) == 0 and int(s_q[0, 3]) == wall  # stuff keeps its class, no instance


def test_per_frame_ids_become_unique_across_frames():
    ins = torch.tensor([[[0, 3]], [[3, 1]]])
    out = per_frame_unique_ids(ins)
    assert out[0, 0, 0] == 0 and len({int(out[0, 0, 1]), int(out[1, 0, 0]), int(out[1, 0, 1])}) == 3
