"""Flight simulation, scene, camera projection, rendering and log formats of vgraph.
May use :mod:`factors`' models; never :mod:`vgraph`."""
