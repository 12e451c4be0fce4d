// A C interface over SUMO's C++ API (libsumocpp.so from the eclipse-sumo wheel) for the optional
// `sumo-cpp` backend (shared/reference/sumo-notes.md §10b): the same calls the Python bridge
// makes, without the interpreter. Every function catches SUMO's exceptions, returns 0 on
// success and -1 on error, and keeps the message for st_last_error.
#include <cstring>
#include <exception>
#include <stdexcept>
#include <string>
#include <vector>

#include <libsumo/libsumo.h>

namespace {
std::string last_error;

std::vector<std::string> strings(int n, const char* const* s) {
    std::vector<std::string> v;
    v.reserve(n);
    for (int i = 0; i < n; i++) {
        v.emplace_back(s[i]);
    }
    return v;
}

template <typename F> int guard(F f) {
    try {
        f();
        return 0;
    } catch (const std::exception& e) {
        last_error = e.what();
    } catch (...) {
        last_error = "unknown SUMO error";
    }
    return -1;
}

// Copies ids joined by '\n' into buf (always NUL-terminated); returns -1 when it does not fit.
int join(const std::vector<std::string>& ids, char* buf, int cap) {
    std::string all;
    for (size_t i = 0; i < ids.size(); i++) {
        if (i) all.push_back('\n');
        all += ids[i];
    }
    if ((int)all.size() + 1 > cap) {
        last_error = "id buffer too small";
        return -1;
    }
    std::memcpy(buf, all.c_str(), all.size() + 1);
    return 0;
}
}  // namespace

extern "C" {

int st_last_error(char* buf, int cap) {
    int n = (int)last_error.size() < cap - 1 ? (int)last_error.size() : cap - 1;
    std::memcpy(buf, last_error.data(), n);
    buf[n] = 0;
    return n;
}

int st_start(int argc, const char* const* argv) {
    return guard([&] { libsumo::Simulation::start(strings(argc, argv)); });
}

int st_load(int argc, const char* const* argv) {
    return guard([&] { libsumo::Simulation::load(strings(argc, argv)); });
}

int st_close() {
    return guard([&] { libsumo::Simulation::close(); });
}

int st_step() {
    return guard([&] { libsumo::Simulation::step(); });
}

int st_time(double* t) {
    return guard([&] { *t = libsumo::Simulation::getTime(); });
}

int st_route_add(const char* id, int n, const char* const* edges) {
    return guard([&] { libsumo::Route::add(id, strings(n, edges)); });
}

int st_vehicle_add(const char* id, const char* route, const char* type, const char* depart_pos,
                   const char* depart_speed) {
    return guard([&] {
        libsumo::Vehicle::add(id, route, type, "now", "best", depart_pos, depart_speed);
    });
}

int st_vehicle_set_speed(const char* id, double v) {
    return guard([&] { libsumo::Vehicle::setSpeed(id, v); });
}

int st_vehicle_set_previous_speed(const char* id, double v) {
    return guard([&] { libsumo::Vehicle::setPreviousSpeed(id, v); });
}

int st_vehicle_set_speed_mode(const char* id, int mode) {
    return guard([&] { libsumo::Vehicle::setSpeedMode(id, mode); });
}

int st_vehicle_take_control(const char* id) {
    return guard([&] {
        libsumo::Vehicle::setSpeedMode(id, 0);
        libsumo::Vehicle::setLaneChangeMode(id, 0);
    });
}

int st_vtype(const char* type, double* decel, double* min_gap) {
    return guard([&] {
        *decel = libsumo::VehicleType::getDecel(type);
        *min_gap = libsumo::VehicleType::getMinGap(type);
    });
}

int st_person_add_walk(const char* id, const char* type, const char* edge, double pos, int n,
                       const char* const* edges, double arrival, double speed) {
    return guard([&] {
        libsumo::Person::add(id, edge, pos, libsumo::DEPARTFLAG_NOW, type);
        libsumo::Person::appendWalkingStage(id, strings(n, edges), arrival, -1, speed);
    });
}

int st_person_set_speed(const char* id, double v) {
    return guard([&] { libsumo::Person::setSpeed(id, v); });
}

// All vehicles (kind 0) or persons (kind 1): ids joined by '\n' into ids, and for each
// x, y, angle, speed, distance (vehicles only; 0 for persons) into poses (5 per entity).
// `skip` is a '\n'-joined list of vehicle ids whose pose is not read (NaN).
int st_read(int kind, const char* skip, char* ids, int ids_cap, double* poses, int cap, int* n) {
    return guard([&] {
        std::vector<std::string> list =
            kind == 0 ? libsumo::Vehicle::getIDList() : libsumo::Person::getIDList();
        if ((int)list.size() * 5 > cap) {
            throw std::runtime_error("pose buffer too small");
        }
        if (join(list, ids, ids_cap) != 0) {
            throw std::runtime_error(last_error);
        }
        const bool skipping = skip[0] != 0;
        const std::string sk = skipping ? std::string("\n") + skip + "\n" : std::string();
        for (size_t i = 0; i < list.size(); i++) {
            double* p = poses + 5 * i;
            const std::string& id = list[i];
            if (kind == 0 && skipping && sk.find("\n" + id + "\n") != std::string::npos) {
                for (int k = 0; k < 5; k++) p[k] = __builtin_nan("");
                continue;
            }
            if (kind == 0) {
                libsumo::TraCIPosition pos = libsumo::Vehicle::getPosition(id);
                p[0] = pos.x;
                p[1] = pos.y;
                p[2] = libsumo::Vehicle::getAngle(id);
                p[3] = libsumo::Vehicle::getSpeed(id);
                p[4] = libsumo::Vehicle::getDistance(id);
            } else {
                libsumo::TraCIPosition pos = libsumo::Person::getPosition(id);
                p[0] = pos.x;
                p[1] = pos.y;
                p[2] = libsumo::Person::getAngle(id);
                p[3] = libsumo::Person::getSpeed(id);
                p[4] = 0.0;
            }
        }
        *n = (int)list.size();
    });
}

// The first collision of this step involving `who`: "collider\nvictim\ntype\nlane" into out
// (empty when there is none).
int st_collision_with(const char* who, char* out, int cap) {
    return guard([&] {
        out[0] = 0;
        for (const libsumo::TraCICollision& c : libsumo::Simulation::getCollisions()) {
            if (c.collider == who || c.victim == who) {
                std::vector<std::string> f = {c.collider, c.victim, c.type, c.lane};
                if (join(f, out, cap) != 0) {
                    throw std::runtime_error(last_error);
                }
                return;
            }
        }
    });
}

}  // extern "C"
