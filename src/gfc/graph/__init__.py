"""The spatial-temporal factor graph: nodes, temporal and spatial factors, compile to a layout."""

from gfc.graph.core import FactorGraph, FrameMap, Layout, Node, SpatialFactor, TemporalFactor
from gfc.graph.spec import load_graph

__all__ = ["FactorGraph", "FrameMap", "Layout", "Node", "SpatialFactor", "TemporalFactor",
           "load_graph"]
