

def perturbed_checkpoint(path, **config):
    """An arl-ndp model (max_disp 64, ``config`` overrides) with every weight nudged off its initial value,
    in eval mode, and its checkpoint at ``path``: a stand-in for a trained model to grow from."""
    import torch

    import ninet

    torch.manual_seed(3)
    model = ninet.create_model("arl-ndp", max_disp=64, **config)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.01)
    return model.eval(), ninet.save_checkpoint(path, model)


def shifted_pair():
    """A 64×128 random left view and the right view it is shifted from by 4 px."""
    import torch

    torch.manual_seed(4)
    left = torch.rand(1, 3, 64, 128)
    return left, torch.roll(left, -4, dims=3)


def grown_from(path, config, refusal: str):
    """A model of ``config`` grown from the checkpoint at ``path`` (``load_weights(grow=True)``), in eval mode,
    after checking that a strict load refuses the checkpoint with a message containing ``refusal``."""
    import pytest

    import ninet
    from ninet.checkpoint import load_weights
    from ninet.errors import CheckpointError

    grown = ninet.create_model(config)
    with pytest.raises(CheckpointError, match=refusal):
        load_weights(grown, path)  # without grow the new weights are refused, naming their keys
    load_weights(grown, path, grow=True)
    return grown.eval()
