// SPDX-License-Identifier: Apache-2.0
/// @file math.h
/// @brief A small 3-vector usable in host and device code (Eigen stays on the host side).
#pragma once

#include <cmath>

#include "langsvr/common.h"

namespace langsvr {

template <class T>
struct Vec3 {
    T x{}, y{}, z{};

    LANGSVR_HOST_DEVICE constexpr Vec3() = default;
    LANGSVR_HOST_DEVICE constexpr Vec3(T x_, T y_, T z_) : x(x_), y(y_), z(z_) {}
    template <class U>
    LANGSVR_HOST_DEVICE explicit constexpr Vec3(const Vec3<U>& o) : x(T(o.x)), y(T(o.y)), z(T(o.z)) {}

    LANGSVR_HOST_DEVICE T& operator[](int i) { return i == 0 ? x : (i == 1 ? y : z); }
    LANGSVR_HOST_DEVICE const T& operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
};

template <class T> LANGSVR_HOST_DEVICE inline Vec3<T> operator+(Vec3<T> a, Vec3<T> b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
template <class T> LANGSVR_HOST_DEVICE inline Vec3<T> operator-(Vec3<T> a, Vec3<T> b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
template <class T> LANGSVR_HOST_DEVICE inline Vec3<T> operator-(Vec3<T> a) { return {-a.x, -a.y, -a.z}; }
template <class T> LANGSVR_HOST_DEVICE inline Vec3<T> operator*(Vec3<T> a, T s) { return {a.x * s, a.y * s, a.z * s}; }
template <class T> LANGSVR_HOST_DEVICE inline Vec3<T> operator*(T s, Vec3<T> a) { return {a.x * s, a.y * s, a.z * s}; }
template <class T> LANGSVR_HOST_DEVICE inline Vec3<T> operator/(Vec3<T> a, T s) { return {a.x / s, a.y / s, a.z / s}; }
template <class T> LANGSVR_HOST_DEVICE inline Vec3<T> mul(Vec3<T> a, Vec3<T> b) { return {a.x * b.x, a.y * b.y, a.z * b.z}; }
template <class T> LANGSVR_HOST_DEVICE inline T dot(Vec3<T> a, Vec3<T> b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
template <class T> LANGSVR_HOST_DEVICE inline Vec3<T> cross(Vec3<T> a, Vec3<T> b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
template <class T> LANGSVR_HOST_DEVICE inline T norm(Vec3<T> a) { return std::sqrt(dot(a, a)); }
template <class T> LANGSVR_HOST_DEVICE inline Vec3<T> normalized(Vec3<T> a) {
    const T n = norm(a);
    return n > T(0) ? a / n : Vec3<T>{};
}

using Vec3f = Vec3<float>;
using Vec3d = Vec3<double>;

}  // namespace langsvr
