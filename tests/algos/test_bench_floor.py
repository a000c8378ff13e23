"""make bench's floor: the multiply-add count and the batches it is measured on."""

import numpy as np
import torch

from mtsearch.bench.floor import MacCounter, filled_buffer, stored_lengths


def test_mac_counter_counts_every_matmul_form_and_autograd_s_too():
    a = torch.randn(4, 5, requires_grad=True)
    b = torch.randn(5, 6)
    batch_a, batch_b = torch.randn(3, 4, 5), torch.randn(3, 5, 7)
    with MacCounter() as counter:
        a @ b  # mm: 4·5·6
        torch.addmm(torch.zeros(6), a, b)  # 4·5·6
        torch.bmm(batch_a, batch_b)  # 3·4·5·7
        torch.baddbmm(torch.zeros(3, 4, 7), batch_a, batch_b)  # 3·4·5·7
        torch.zeros(5, 7).addmm_(a.detach().T, torch.randn(4, 7))  # 5·4·7
        torch.einsum("kij,kjl->kil", batch_a, batch_b)  # a bmm underneath
    assert counter.macs == 2 * 120 + 3 * 420 + 140
    with MacCounter() as counter:
        (a @ b).sum().backward()  # forward 120; backward dA = dY·Bᵀ, 4·6·5
    assert counter.macs == 240


def test_the_count_ignores_elementwise_work():
    x = torch.randn(100, 100)
    with MacCounter() as counter:
        torch.tanh(x * x + 1).sum()
    assert counter.macs == 0


def test_filled_buffer_episodes_have_the_given_lengths():
    lengths = np.array([[400] * 30 + [17, 250], [5] * 32])
    buf = filled_buffer(lengths)
    mask = buf.mask.numpy()
    np.testing.assert_array_equal(mask.sum(-1), lengths)
    term = buf.terminated.numpy()
    # Only episodes that end before the time limit end terminated, on their last step.
    assert term[0, :30].sum() == 0 and term[0, 30, 16] == 1 and term[0, 31, 249] == 1
    assert term.sum() == 2 + 32
    batch = buf.sample([np.random.default_rng(0), np.random.default_rng(1)], 32)
    assert np.all(np.diff(batch.lengths, axis=1) <= 0)  # longest first


def test_stored_lengths_are_the_stored_runs_second_halves(tmp_path):
    assert stored_lengths("qmix", root=str(tmp_path)) is None
    lengths = stored_lengths("qmix")
    assert lengths is not None and lengths.min() >= 1 and lengths.max() <= 400
