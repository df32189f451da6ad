"""The paper's steps as plain array functions, each with a thin node declaration.

Every module here is imported by the engine's registry (``graph.registry``); a module declares
its nodes with :func:`graph.node.declare` and its file writers with :func:`graph.registry.writer`.
"""
