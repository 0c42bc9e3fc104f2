"""Loads brickvol's ParaView reader (paraview_plugin.py) into pvpython,
pvbatch or the GUI's Python shell:

    from brickvol.paraview_load import load
    load(globals())                       # then BrickvolReader(FileName=...)

Debian's ParaView 5.11 on Python 3.11 fails to load any Python plugin
("cannot import name 'getargspec' from 'inspect'": ParaView's
paraview/detail/pythonalgorithm.py still imports what Python 3.11 removed);
load() supplies that function from inspect.getfullargspec first, which is
all that module uses of it (the number of a method's arguments)."""
import inspect
import os


def _shim():
    if hasattr(inspect, "getargspec"):
        return
    def getargspec(func):  # noqa: E306 - what pythonalgorithm.py reads: .args
        return inspect.getfullargspec(func)
    inspect.getargspec = getargspec


def load(ns=None):
    """Registers the reader with ParaView's server manager; with ns (a
    namespace such as globals()), BrickvolReader becomes callable there, as
    paraview.simple.LoadPlugin does."""
    _shim()
    from paraview.simple import LoadPlugin
    return LoadPlugin(os.path.join(os.path.dirname(os.path.abspath(__file__)), "paraview_plugin.py"),
                      ns=ns)
