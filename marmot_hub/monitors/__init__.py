"""Runtime monitors: MarMot's metamorphic relations and the paper's baselines (SPEC §9, §12)."""

from marmot_hub.errors import MarmotError
from marmot_hub.models import AUTOENCODERS
from marmot_hub.monitors.base import BUILT_IN, Monitor, MonitorContext, MonitorUnavailable, build_monitor, checked_scores, register
from marmot_hub.monitors.ensemble import Ensemble
from marmot_hub.monitors.filtering import ar_filter, false_alarm_threshold, gamma_threshold, paper_threshold
from marmot_hub.monitors.live import LiveMonitor
from marmot_hub.monitors.mc_dropout import MCDropout
from marmot_hub.monitors.metamorphic import MetamorphicMonitor, MetamorphicSuite
from marmot_hub.monitors.relations import RELATIONS, MetamorphicRelation, get_mr, register_mr
from marmot_hub.monitors.selforacle import SelfOracle


def _metamorphic(name):
    return lambda ctx: MetamorphicMonitor(ctx.load(ctx.driver), get_mr(name))


def _selforacle(kind):
    def factory(ctx):
        names = ctx.index.names("autoencoder", kind=kind)
        if not names:
            raise MarmotError(f"SelfOracle-{kind}: no {kind} autoencoder in {ctx.index.file}")
        return SelfOracle(ctx.load(names[0]), f"SelfOracle-{kind}")

    return factory


def _ensemble(ctx):
    members = ctx.names("mutant" if ctx.group != ctx.driver else "ensemble_member")
    if len(members) < 2:
        raise MonitorUnavailable(f"Ensemble: {len(members)} model(s) of {ctx.group} in {ctx.index.file}; an ensemble needs 2")
    return Ensemble([ctx.load(n) for n in members])


def _mc_dropout(ctx):
    names = ctx.names("mcdropout")
    if not names:
        raise MonitorUnavailable(f"MCDropout: no MC-dropout model for {ctx.group} in {ctx.index.file}")
    return MCDropout(ctx.load(names[0]))


for _name in RELATIONS:
    register(_name)(_metamorphic(_name))
for _kind in AUTOENCODERS:
    register(f"SelfOracle-{_kind}")(_selforacle(_kind))
register("Ensemble")(_ensemble)
register("MCDropout")(_mc_dropout)
MONITOR_NAMES = tuple(BUILT_IN)  # the built-in monitors, in registration order

__all__ = ["BUILT_IN", "MONITOR_NAMES", "RELATIONS", "Ensemble", "LiveMonitor", "MCDropout", "MetamorphicMonitor", "MetamorphicSuite",
           "MetamorphicRelation", "Monitor", "MonitorContext", "MonitorUnavailable", "SelfOracle", "ar_filter", "build_monitor",
           "checked_scores", "false_alarm_threshold", "gamma_threshold", "get_mr", "paper_threshold", "register",
           "register_mr"]
