"""The fusions, as one table: name -> module, label, whether it learns beta, its parameters.

Everything that names a fusion reads this table: ``RunConfig.fusion`` (so the API schema and the
launch form), the presets, the method labels of grouped results, the dashboard
(``GET /api/fusions``) and ``trainer.models.fusion.make_fusion``. Adding a fusion is one module
(an ``nn.Module`` built as ``cls(size, **params)`` with an ``output_size``) and one row here.

The table imports no torch: the API and the config read it without loading the networks.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FusionSpec:
    module: str  # "package.module:Class", imported when a network is built
    label: str  # how results name the method; "{field}" is filled from the run's config
    learns_betas: bool  # logs fusion/beta_v and fusion/beta_a (CRFN's fusion controller)
    params: tuple[str, ...] = ()  # RunConfig fields passed to the module by name
    in_paper: bool = False  # has Table 1-style presets (paper scale and *-quick)
    preset_label: str = ""  # the presets' description of it (defaults to ``label``)
    # The paper's short name (figure legends, LaTeX tables: AV-Nav, CRFN, w/o FC); defaults
    # to ``label``. Exports fall back to ``label`` where two groups would share it.
    paper_label: str = ""

    def method_label(self, config: dict) -> str:
        return self.label.format(**{p: config.get(p) for p in self.params})

    def paper_method_label(self, config: dict) -> str:
        return (self.paper_label or self.label).format(**{p: config.get(p) for p in self.params})


FUSIONS: dict[str, FusionSpec] = {
    "concat": FusionSpec(
        "trainer.models.fusion:ConcatFusion",
        "AV-Nav (concat)",
        learns_betas=False,
        in_paper=True,
        preset_label="SoundSpaces AV-Nav baseline",
        paper_label="AV-Nav",
    ),
    "crfn": FusionSpec(
        "trainer.models.fusion:CRFNFusion",
        "CRFN (β={beta_init})",
        learns_betas=True,
        params=("beta_init", "interaction_layers"),
        in_paper=True,
        preset_label="CRFN, beta_init 0.2",  # RunConfig's default
        paper_label="CRFN",
    ),
    "crfn-nofc": FusionSpec(
        "trainer.models.fusion:CRFNNoFCFusion",
        "CRFN w/o fusion controller",
        learns_betas=False,
        params=("interaction_layers",),
        in_paper=True,
        paper_label="w/o FC",
    ),
    "crfn-fixed": FusionSpec(
        "trainer.models.fusion:CRFNFixedFusion",
        "CRFN, β fixed at {beta_init}",
        learns_betas=False,  # they stay at beta_init: nothing to plot
        params=("beta_init", "interaction_layers"),
    ),
    "concat-matched": FusionSpec(
        "trainer.models.fusion:ConcatMatchedFusion",
        "concat with CRFN's parameters",
        learns_betas=False,
        params=("interaction_layers",),
    ),
    "concat-ln": FusionSpec(
        "trainer.models.fusion:ConcatLNFusion",
        "concat + LayerNorm",
        learns_betas=False,
    ),
    "attention": FusionSpec(
        "trainer.models.fusion:AttentionFusion",
        "Self-attention fusion",
        learns_betas=False,
    ),
}


def fusion_spec(name: str) -> FusionSpec:
    try:
        return FUSIONS[name]
    except KeyError:
        raise ValueError(f"fusion={name!r} is not one of {', '.join(FUSIONS)}") from None
