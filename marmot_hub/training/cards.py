"""Model cards: huggingface_hub ModelCard rendered from the case study's template of the model's architecture."""

from __future__ import annotations

from pathlib import Path

from huggingface_hub import ModelCard, ModelCardData

DESCRIPTIONS = {
    "driving": "The original driving model of the case study in the MarMot benchmark.",
    "ensemble_member": "A member of the Ensemble monitor: the driving model retrained with another seed and split.",
    "mcdropout": "The driving model with dropout between all layers, sampled {config.mc_passes} times by the MC Dropout monitor.",
    "mutant": "A DeepCrime mutant of the driving model: a faulty model whose closed-loop drives are internal anomalies.",
    "autoencoder": "A SelfOracle autoencoder: its reconstruction error on the camera frame is the monitor's score.",
}


def write_card(folder: Path, spec, result, preset: str, sources: list[dict], case) -> None:
    """README.md of a model folder (replaces the mixin's generic card)."""
    data = ModelCardData(
        library_name="marmot_hub",
        tags=["marmot", "runtime-monitoring", "autonomous-driving", "lerobot", spec.role],
        datasets=[f"marmot/{s['name']}" for s in sources],
        license="mit",
    )
    card = ModelCard.from_template(
        data,
        template_path=case.card_template(spec.config.architecture),
        name=spec.name,
        description=DESCRIPTIONS[spec.role].format(config=spec.config),
        spec=spec,
        config=vars(spec.config),
        fit=vars(spec.fit),
        result=result,
        preset=preset,
        recipe=case.recipe_file(spec.family).name,
        case_study=case,
        sources=sources,
    )
    card.save(folder / "README.md")
