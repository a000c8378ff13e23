import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    # Tiny networks: intra-op threads only add overhead on the shared CI cores.
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
