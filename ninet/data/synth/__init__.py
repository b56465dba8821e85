"""The synthetic-scene engine: textured planes and shapes at random depths, rendered into an exact stereo pair.

``config`` (SynthConfig), ``shapes`` (planes, ellipses, polygons, strips), ``textures`` (procedural
and photo), ``sampling`` (scene layouts), ``scene`` (render_scene: images, disparity, normals,
occlusion), ``dataset`` (scenes on the fly, for training) and ``writer`` (scenes on disk, in the
FlyingThings3D layout).
"""
