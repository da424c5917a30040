"""Flight simulation, scene, camera projection, rendering and log formats of vgraph.
May use :mod:`vgraph.factors`' models; never :mod:`vgraph`."""
