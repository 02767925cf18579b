"""Runtime monitors: MarMot's metamorphic relations and the paper's baselines (SPEC §9, §12)."""

from marmot_hub.errors import MarmotError
from marmot_hub.monitors.base import BUILT_IN, Monitor, MonitorContext, build_monitor, checked_scores, register
from marmot_hub.monitors.ensemble import Ensemble
from marmot_hub.monitors.filtering import ar_filter, false_alarm_threshold, gamma_threshold, paper_threshold
from marmot_hub.monitors.live import LiveMonitor
from marmot_hub.monitors.mc_dropout import MCDropout
from marmot_hub.monitors.metamorphic import MetamorphicMonitor
from marmot_hub.monitors.relations import RELATIONS, MetamorphicRelation, get_mr, register_mr
from marmot_hub.monitors.selforacle import SelfOracle

MONITOR_NAMES = ("MR1", "MR2", "MR3", "MR4", "MR5", "SelfOracle-SAE", "SelfOracle-DAE", "SelfOracle-CAE",
                 "SelfOracle-VAE", "Ensemble", "MCDropout")


def _metamorphic(name):
    return lambda ctx: MetamorphicMonitor(ctx.load(ctx.driver), [get_mr(name)])


def _selforacle(kind):
    def factory(ctx):
        names = [e["name"] for e in ctx.index if e["role"] == "autoencoder" and e["kind"] == kind]
        if not names:
            raise MarmotError(f"SelfOracle-{kind}: no {kind} autoencoder in {ctx.models}/index.json")
        return SelfOracle(ctx.load(names[0]), f"SelfOracle-{kind}")

    return factory


def _ensemble(ctx):
    members = ctx.names("mutant" if ctx.group != ctx.driver else "ensemble_member")
    return Ensemble([ctx.load(n) for n in members])


def _mc_dropout(ctx):
    names = ctx.names("mcdropout")
    if not names:
        raise MarmotError(f"MCDropout: no MC-dropout model for {ctx.group} in {ctx.models}/index.json")
    return MCDropout(ctx.load(names[0]))


for _name in ("MR1", "MR2", "MR3", "MR4", "MR5"):
    register(_name)(_metamorphic(_name))
for _kind in ("SAE", "DAE", "CAE", "VAE"):
    register(f"SelfOracle-{_kind}")(_selforacle(_kind))
register("Ensemble")(_ensemble)
register("MCDropout")(_mc_dropout)

__all__ = ["BUILT_IN", "MONITOR_NAMES", "RELATIONS", "Ensemble", "LiveMonitor", "MCDropout", "MetamorphicMonitor",
           "MetamorphicRelation", "Monitor", "MonitorContext", "SelfOracle", "ar_filter", "build_monitor",
           "checked_scores", "false_alarm_threshold", "gamma_threshold", "get_mr", "paper_threshold", "register",
           "register_mr"]
