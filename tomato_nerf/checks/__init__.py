"""Input checks, each problem said in one line with its fix (:class:`~tomato_nerf.errors.InputError`), before any work.

* :mod:`.output_dir`: can the output folder be created and written;
* :mod:`.scene_files`: a nerfstudio-data scene's transforms.json, images, masks and point cloud;
* :mod:`.thumbnails`: images and masks read small, for the content checks;
* :mod:`.camera_layout`: the cameras' geometry (centres' span, duplicate poses, overlap, the masks' visual hull);
* :mod:`.scene_content`: can the scene's content be learned (frame counts, constant images, empty masks, the above);
* :mod:`.before_training`: all of them, for ``ns-train``'s config and for a scene a command has just written.

Each module imports only modules listed above it.
"""
