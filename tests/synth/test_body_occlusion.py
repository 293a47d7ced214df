"""Occlusion boundaries of the rendered body (5.3.2): where one leg crosses the other in a side view."""

import numpy as np

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.camera import Camera
from gaitfit.render import face_adjacency, occlusion_edges, render
from gaitfit.shape import body_mesh
from gaitfit.synth.mean_gait import mean_gait
from gaitfit.synth.trial import full_body_states


def test_legs_crossing_in_a_side_view_give_occlusion_edges_on_the_legs():
    full, legs = load_model("full_body"), load_model("legs")
    track = mean_gait(60, 50.0, seed=0)
    x = full_body_states(full, track.x, len(legs.dofs))
    L = lengths_from_height(full, 1.75)
    mesh = body_mesh(full, L, 1.75, detail=0.7)
    adjacency = face_adjacency(mesh.faces, rings=2)
    # the frame where the ankles are closest in x: mid-swing, one shank passes the other
    a = landmark_positions(legs, track.x, track.lengths, ["ankle_l", "ankle_r"])
    f = int(np.argmin(np.abs(a[:, 0, 0] - a[:, 1, 0])))
    pelvis = track.x[f, :3]
    cam = Camera.looking_at(
        "side", pelvis + [0.0, -4.0, 0.1], pelvis * [1, 1, 0] + [0, 0, 0.6], 800, 320, 480
    )
    r = render(cam, mesh.pose(full, x[f], L), mesh.faces, mesh.colours)
    edges = occlusion_edges(r, adjacency)
    rows = np.nonzero(edges)[0]
    hip_row = cam.project(pelvis[None])[0, 1]
    assert edges.sum() > 20
    assert np.mean(rows > hip_row) > 0.5  # mostly below the hips: the legs (and the arm over the trunk)
    assert np.all(r.silhouette[edges])
