"""Interaction labels from body and object motion: contacts, actions, forces, resistance.

One function for every source of motion (the FORCE import, the tracking
pipeline, augmentation), so that real, simulated and imported data get
identical labels: :func:`label_interaction` chains :mod:`processing.contacts`,
:mod:`processing.actions` and :mod:`processing.forces`. Failed attempts (the
object never moves) get their force afterwards with
:func:`processing.forces.failed_force`, from a maximum over the whole dataset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from processing.actions import ActionConfig, hard_labels, object_interaction, soft_channels
from processing.contacts import ContactConfig, hand_contacts
from processing.forces import ForceConfig, fill_static, moving_force, resistance_of
from processing.kinematics import horizontal
from processing.objects import ObjectMesh


@dataclass
class Labels:
    """Per-frame labels of one sequence (T frames).

    contacts : (T, 2) bool [left, right]; contact_points : (T, 2, 3) metres, object
    frame (NaN without contact); hand_dist : (T, 2) metres; actions : (T, 5) float32 soft
    channels; labels : (T,) int hard action; force : (T, 3) newtons, world (before the
    failed-attempt rule); resistance : (T,) newtons; moving : (T,) bool object moving;
    fail_dir : (T, 3) unit vectors, world, the direction of a failed attempt's force.
    """

    contacts: np.ndarray
    contact_points: np.ndarray
    hand_dist: np.ndarray
    actions: np.ndarray
    labels: np.ndarray
    force: np.ndarray
    resistance: np.ndarray
    moving: np.ndarray
    fail_dir: np.ndarray


def label_interaction(hand_world: dict[str, np.ndarray], pelvis: np.ndarray,
                      obj_rot: np.ndarray, obj_trans: np.ndarray, mesh: ObjectMesh,
                      action_class: str, mass_kg: float, fps: float,
                      contact: ContactConfig, action: ActionConfig, force: ForceConfig
                      ) -> Labels:
    """Label one sequence.

    hand_world : {'left', 'right'}: (T, N, 3) metres, world (y up), hand skin vertices
    pelvis : (T, 3) metres, world, the pelvis joint
    obj_rot : (T, 3, 3) object-to-world rotations; obj_trans : (T, 3) metres, world
    action_class : ``carry`` or ``push_pull``; mass_kg : object + added mass
    """
    t = obj_trans.shape[0]
    contacts, points, dists = hand_contacts(hand_world, obj_rot, obj_trans, mesh, contact,
                                            fps)
    inter = object_interaction(obj_trans, pelvis, contacts, action_class, fps, action)
    labels = hard_labels(inter, pelvis, action_class, fps, action)
    actions = soft_channels(labels, fps, action.transition_s)
    touching = contacts.any(axis=1)
    moving = inter.moving  # static contact frames (also on a raised support) ramp, see forces
    f = fill_static(moving_force(obj_trans, action_class, mass_kg, fps, force),
                    touching, moving & touching)
    resistance = np.where(touching, resistance_of(action_class, mass_kg, force), 0.0)
    if action_class == "carry":
        fail_dir = np.tile([0.0, 1.0, 0.0], (t, 1))
    else:
        d = horizontal(obj_trans - pelvis)
        fail_dir = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    return Labels(contacts, points, dists, actions, labels, f, resistance, moving, fail_dir)
