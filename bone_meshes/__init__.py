"""Canonical bone meshes (right hand) and their table; see handmodel.bones and NOTICE."""
