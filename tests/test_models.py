"""Models: save/load the Hugging Face way, safetensors only, clear errors; mutations; trainer."""

import json
import pickle
import numpy as np
import pytest
import torch
from torch import nn

from marmot_hub.case_studies import get_case_study
from marmot_hub.errors import MarmotError
from marmot_hub.models import ARCHITECTURES, Dave2Config, Dave2Net, LeoRoverConfig, LeoRoverNet, SelfOracleAutoencoder, load_model
from marmot_hub.models.dropout import IntegerMaskDropout
from marmot_hub.models.selforacle.modeling_selforacle import upsampled_conv
from marmot_hub.training.augment import selforacle_augment
from marmot_hub.training.mutations import Mutation, apply_mutation
from marmot_hub.training.trainer import FitConfig, backward, fit

LEOROVER = get_case_study("leorover")
FRAMES = np.random.default_rng(0).integers(0, 256, (6, *LEOROVER.image_shape), dtype=np.uint8)

MODELS = [
    LeoRoverNet(LeoRoverConfig()),
    LeoRoverNet(LeoRoverConfig(mc_dropout=True)),
    *[SelfOracleAutoencoder(LEOROVER.autoencoder_config(k)) for k in ("SAE", "DAE", "CAE", "VAE")],
]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: f"{m.architecture}-{getattr(m.config, 'kind', None) or getattr(m.config, 'mc_dropout', '')}")
def test_save_and_load_give_identical_outputs(model, tmp_path):
    model.save_pretrained(tmp_path)
    assert {p.name for p in tmp_path.iterdir()} >= {"model.safetensors", "config.json"}
    for loaded in (type(model).from_pretrained(tmp_path), load_model(tmp_path)):
        assert type(loaded) is type(model) and loaded.config == model.config
        assert np.array_equal(loaded.predict(FRAMES), model.predict(FRAMES))


def test_predict_shapes_and_frame_checks():
    assert MODELS[0].predict(FRAMES).shape == (6, 2) and MODELS[0].predict(FRAMES).dtype == np.float32
    assert MODELS[2].predict(FRAMES).shape == (6,)
    for bad in (FRAMES.astype(np.float32), FRAMES[:, :100], FRAMES[0]):
        with pytest.raises(ValueError, match="expected uint8 array of shape"):
            MODELS[0].predict(bad)


class Boom:
    """Unpickling this would create a file: proof that a pickle was never loaded."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_pickle_offered_as_weights_is_refused_unread(tmp_path):
    MODELS[0].save_pretrained(tmp_path)
    (tmp_path / "model.safetensors").unlink()
    marker = tmp_path / "unpickled"
    (tmp_path / "pytorch_model.bin").write_bytes(pickle.dumps(Boom(marker)))
    with pytest.raises(MarmotError, match="pickled weights are refused"):
        load_model(tmp_path)
    assert not marker.exists()


def test_bad_model_folders_give_one_line_errors(tmp_path):
    MODELS[0].save_pretrained(tmp_path / "ok")
    cases = {}
    corrupt = tmp_path / "corrupt"
    MODELS[0].save_pretrained(corrupt)
    (corrupt / "model.safetensors").write_bytes(b"not a safetensors file")
    cases[corrupt] = "not loadable safetensors"
    alien = tmp_path / "alien"
    MODELS[0].save_pretrained(alien)
    (alien / "config.json").write_text(json.dumps({"architecture": "resnet-9000"}))
    cases[alien] = "unknown architecture 'resnet-9000'"
    broken = tmp_path / "broken"
    MODELS[0].save_pretrained(broken)
    (broken / "config.json").write_text("{not json")
    cases[broken] = "corrupt model config"
    empty = tmp_path / "empty"
    empty.mkdir()
    cases[empty] = "missing model weights"
    cases[tmp_path / "nowhere"] = "no such model folder"
    shapes = tmp_path / "shapes"
    LeoRoverNet(LeoRoverConfig()).save_pretrained(shapes)
    SelfOracleAutoencoder(LEOROVER.autoencoder_config("SAE")).save_pretrained(tmp_path / "ae")
    (shapes / "model.safetensors").write_bytes((tmp_path / "ae" / "model.safetensors").read_bytes())
    cases[shapes] = "not loadable safetensors"
    for folder, needle in cases.items():
        with pytest.raises(MarmotError, match=needle) as info:
            load_model(folder)
        assert "\n" not in str(info.value) and str(folder) in str(info.value)


def test_mutations_change_what_they_should():
    rng = np.random.default_rng(0)
    masks = torch.zeros((200, 1, 120, 160), dtype=torch.uint8)
    labels = torch.zeros((200, 2))
    fit_cfg = FitConfig()
    m, y, cfg = apply_mutation(Mutation("HLR", 0.01), masks, labels, fit_cfg, rng, 1)
    assert cfg.lr == 0.01 and m is masks and y is labels
    m, y, cfg = apply_mutation(Mutation("TAN", 0.25), masks, labels, fit_cfg, rng, 1)
    assert abs(m.float().mean().item() - 0.25) < 0.01 and masks.sum() == 0 and cfg == fit_cfg
    m, y, cfg = apply_mutation(Mutation("TCL", 0.2), masks, labels, fit_cfg, rng, 1)
    changed = (y != 0).any(1)
    assert 0.1 < changed.float().mean() < 0.3 and labels.abs().sum() == 0
    assert (y[changed, 0] >= 0).all() and (y[changed, 0] < 0.5).all() and (y[changed, 1].abs() <= 2).all()
    with pytest.raises(MarmotError):
        Mutation("XYZ", 0.1)
    with pytest.raises(MarmotError):
        Mutation("TAN", 1.5)


def test_training_data_and_epoch_mutations():
    """TRD drops samples at random, TUD only sharp turns (top quarter of |steering|), HNE cuts epochs."""
    rng = np.random.default_rng(0)
    inputs = torch.arange(1000, dtype=torch.uint8).reshape(1000, 1, 1, 1)
    labels = torch.zeros((1000, 2))
    labels[:, 1] = torch.linspace(-2, 2, 1000)
    m, y, _ = apply_mutation(Mutation("TRD", 0.3), inputs, labels, FitConfig(), rng, 1)
    assert 650 < len(m) < 750 and len(y) == len(m) and len(labels) == 1000
    m, y, _ = apply_mutation(Mutation("TUD", 0.8), inputs, labels, FitConfig(), rng, 1)
    sharp = labels[:, 1].abs() >= np.quantile(labels[:, 1].abs().numpy(), 0.75)
    kept_sharp = int((y[:, 1].abs() >= labels[:, 1].abs()[sharp].min()).sum())
    assert len(y) == 1000 - int(sharp.sum()) + kept_sharp and 30 < kept_sharp < 70  # ~20% of 250 sharp turns kept
    _, _, cfg = apply_mutation(Mutation("HNE", 3), inputs, labels, FitConfig(epochs=30), rng, 1)
    assert cfg.epochs == 3
    with pytest.raises(MarmotError, match="integer >= 1"):
        Mutation("HNE", 0.5)


def test_augmentation_is_seeded_and_keeps_shape():
    yuv = torch.from_numpy(np.random.default_rng(1).integers(0, 256, (8, 3, 80, 160), dtype=np.uint8))
    (a, _), (b, _) = (selforacle_augment(0.6)(yuv, None, np.random.default_rng(3)) for _ in range(2))
    assert a.shape == yuv.shape and a.dtype == torch.uint8 and torch.equal(a, b) and not torch.equal(a, yuv)
    assert torch.equal(selforacle_augment(0.0)(yuv, None, np.random.default_rng(3))[0], yuv)


@pytest.mark.parametrize("bf16", [False, True])  # True: bfloat16 autocast where the CPU has it, else fp32 again
def test_fit_learns_and_is_deterministic(bf16):
    rng = np.random.default_rng(0)
    masks = torch.from_numpy((rng.random((256, 1, 120, 160)) < 0.1).astype(np.uint8))
    masks[:128, :, :, :80] = 1  # the left half lit: steer left
    labels = torch.zeros((256, 2))
    labels[:128, 1] = 0.5
    cfg = FitConfig(epochs=6, batch_size=32, patience=6, bf16=bf16)  # bf16 is still at 0.036 after 4 epochs, fp32 at 0.016
    results = []
    for _ in range(2):
        torch.manual_seed(1)
        model = LeoRoverNet(LeoRoverConfig())
        results.append((fit(model, LeoRoverNet.training_loss, masks, labels, cfg, seed=1, desc="test"), model.state_dict()))
    first, second = results
    assert first[0].val_loss < 0.5 * 0.7 * 0.0625  # well below predicting the mean angular command
    assert first[0].val_loss == second[0].val_loss
    assert all(torch.equal(first[1][k], second[1][k]) for k in first[1])


def test_a_batch_in_slices_has_the_whole_batchs_gradient():
    # Dave-2 trains its batches of 128 in slices of 64; with RAW's regulariser in the loss, each slice's
    # term must count by its share too. 130 frames: slices of 65, as tensor_split cuts them.
    torch.manual_seed(0)
    model = Dave2Net(Dave2Config(dropout=0.0, layer_regularisation={"3": "l1_l2"}))
    x = torch.randint(0, 256, (130, 3, 80, 160), dtype=torch.uint8)
    y = torch.rand(130, 1) - 0.5
    grads = []
    for slice_size in (130, model.batch_slice, 13):
        model.zero_grad()
        backward(model, Dave2Net.training_loss, x, y, slice_size, autocast=False)
        grads.append([p.grad.clone() for p in model.parameters()])
    assert model.batch_slice == 64
    for sliced in grads[1:]:
        assert all((a - b).abs().max() < 1e-4 * a.abs().max() for a, b in zip(grads[0], sliced))  # float rounding: 1e-5 seen


@pytest.mark.parametrize("layout", ["channels_last", "transposed"])
def test_integer_mask_dropout_keeps_1_minus_p_and_the_expected_value(layout):
    x = torch.rand(16, 24, 58, 78) + 0.5
    x = x.contiguous(memory_format=torch.channels_last) if layout == "channels_last" else x.transpose(2, 3)
    x.requires_grad_()
    dropout = IntegerMaskDropout(0.05).train()
    torch.manual_seed(3)
    out = dropout(x)
    kept = out != 0
    assert abs(kept.float().mean().item() - 0.95) < 1e-3  # 1.7 M elements: the kept fraction's std is 1.7e-4
    scale = (out[kept] / x[kept]).detach()
    assert torch.allclose(scale, scale[0]) and abs(scale[0].item() * 0.95 - 1) < 3e-5  # kept values scaled by 1 / 0.95
    assert out.shape == x.shape and out.stride() == (x.stride() if layout == "channels_last" else x.contiguous().stride())
    out.sum().backward()
    assert torch.equal(x.grad != 0, kept) and torch.allclose(x.grad[kept], scale[0])
    torch.manual_seed(3)
    assert torch.equal(dropout(x), out)  # torch's seeded generator: a seeded training repeats
    assert not torch.equal(dropout(x), out)
    assert dropout.eval()(x) is x and torch.equal(IntegerMaskDropout(1.0).train()(x), torch.zeros_like(x))


def test_architecture_is_named_once_by_the_config():
    """The modeling class is found from its config's architecture (lerobot's factory style)."""
    assert ARCHITECTURES == {"dave2": Dave2Net, "leorover-net": LeoRoverNet, "selforacle-autoencoder": SelfOracleAutoencoder}
    assert MODELS[0].architecture == LeoRoverConfig.architecture and MODELS[2].architecture == "selforacle-autoencoder"
    assert MODELS[0].action_names == LEOROVER.action_names and MODELS[0].steering_index == LEOROVER.steering_index == 1


def test_autoencoder_input_follows_the_case_study():
    """The LeoRover autoencoders see the whole 120x160 frame resized to 80x160, as YUV (the reference
    resizes the driver's crop)."""
    config = LEOROVER.autoencoder_config("SAE")
    assert (config.frame_shape, config.input_shape, config.crop_top) == ([120, 160], [80, 160], 0)
    assert tuple(SelfOracleAutoencoder(config).preprocess(FRAMES).shape) == (6, 3, 80, 160)
    with pytest.raises(ValueError, match="unknown autoencoder 'XAE'"):
        SelfOracleAutoencoder(LEOROVER.autoencoder_config("XAE"))


def test_layers_follow_the_reference_models():
    """The rover's dense 100 and 50 are linear (marmot utils/sut.py); SelfOracle's DAE has a sigmoid
    bottleneck and the CAE a batch norm on its output convolution (selforacle/.../autoencoders)."""
    rover = MODELS[0]
    assert [type(m) for m in rover.dense] == [nn.Linear, nn.Dropout, nn.Linear, nn.Dropout]
    dae, cae = MODELS[3], MODELS[4]
    assert [type(m) for m in dae.encoder][-2:] == [nn.Linear, nn.Sigmoid] and dae.encoder[-2].out_features == 64
    assert [type(m) for m in cae.decoder][-3:] == [nn.Upsample, nn.Conv2d, nn.BatchNorm2d]


def test_the_vae_trains_on_the_reconstruction_alone_and_scores_a_sampled_latent():
    """No KL term (both references compile their VAE with the MSE alone), and the decoder gets a
    sampled latent when scoring too: the noise comes from the generator given, frame after frame."""
    vae = MODELS[5]
    images = vae.preprocess(FRAMES)
    torch.manual_seed(3)
    loss = vae.training_loss(images, None)
    torch.manual_seed(3)
    assert torch.equal(loss, ((vae(images).float() - images.float() / 255) ** 2).mean())

    def scores(seed, *parts):
        rng = np.random.default_rng(seed)
        return np.concatenate([vae.predict(FRAMES[part], rng) for part in parts])

    whole = scores(1, slice(None))
    assert np.allclose(whole, scores(1, slice(0, 1), slice(1, 4), slice(4, None)), rtol=1e-5)  # batch sizes round apart
    assert not np.allclose(whole, scores(2, slice(None)), rtol=1e-3)
    assert np.array_equal(vae.predict(FRAMES), vae.predict(FRAMES))  # the default generator is seeded


def test_the_cae_reconstructs_through_its_last_upsampling_and_convolution_run_as_one():
    """upsampled_conv gives the plain layers' output and gradient (odd map sizes: the borders too),
    and the CAE's decoder keeps the plain nn.Sequential's weights and their names."""
    torch.manual_seed(0)
    conv, x = nn.Conv2d(5, 3, 3, padding=1), torch.randn(2, 5, 7, 9, requires_grad=True)
    plain = conv(nn.functional.interpolate(x, scale_factor=2))
    fused = upsampled_conv(x, conv)
    assert torch.allclose(fused, plain, atol=1e-5)
    grads = [torch.autograd.grad(out.square().sum(), (x, conv.weight, conv.bias)) for out in (plain, fused)]
    assert all(torch.allclose(g_fused, g_plain, rtol=1e-4, atol=1e-4) for g_plain, g_fused in zip(*grads))
    model = MODELS[4]
    assert model.config.kind == "CAE"
    as_plain = nn.Sequential(*model.decoder)
    assert list(model.decoder.state_dict()) == list(as_plain.state_dict())
    with torch.no_grad():
        code = model.encoder(torch.rand(2, 3, *model.config.input_shape).contiguous(memory_format=torch.channels_last))
        assert torch.allclose(model.decoder.eval()(code), as_plain.eval()(code), atol=1e-5)
