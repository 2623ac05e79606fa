"""Small quaternion / rotation helpers (MuJoCo's wxyz convention unless named).

Written for jit/vmap: branch-free and safe at zero rotation angles.
"""

import jax.numpy as jnp


def quat_mul(a, b):
    """Hamilton product a * b of wxyz quaternions."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q):
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], q.dtype)


def axis_angle_to_quat(rotvec):
    """Rotation vector (axis * angle) to a unit wxyz quaternion."""
    angle = jnp.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle, with its limit 0.5 at angle -> 0.
    safe = jnp.where(angle > 1e-8, angle, 1.0)
    scale = jnp.where(angle > 1e-8, jnp.sin(half) / safe, 0.5)
    return jnp.concatenate([jnp.cos(half), rotvec * scale], axis=-1)


def quat_to_mat(q):
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def rotate(q, v):
    """Rotate vector v by quaternion q."""
    return jnp.einsum("...ij,...j->...i", quat_to_mat(q), v)


def wxyz_to_xyzw(q):
    return jnp.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def yaw_quat(yaw):
    """wxyz quaternion of a rotation by `yaw` about world z."""
    return jnp.stack([jnp.cos(yaw / 2), jnp.zeros_like(yaw), jnp.zeros_like(yaw), jnp.sin(yaw / 2)], axis=-1)


def mat_to_euler_xyz(m):
    """Angles (a, b, c) with m = Rx(a) @ Ry(b) @ Rz(c) (intrinsic x-y-z)."""
    b = jnp.arcsin(jnp.clip(m[..., 0, 2], -1.0, 1.0))
    a = jnp.arctan2(-m[..., 1, 2], m[..., 2, 2])
    c = jnp.arctan2(-m[..., 0, 1], m[..., 0, 0])
    return jnp.stack([a, b, c], axis=-1)
