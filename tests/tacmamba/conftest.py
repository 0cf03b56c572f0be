"""The encoder tests run torch on one thread.

Their tensors are tiny (a step is a few thousand MACs), so a second intra-op thread only adds synchronisation;
on a shared 2-core machine it made a 1000-tick step loop 30x slower (41 s instead of 1.2 s).
"""

import pytest


@pytest.fixture(autouse=True)
def one_torch_thread():
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
