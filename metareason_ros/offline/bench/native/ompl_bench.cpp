// Benchmark-only native reproduction of metareason_ros.core.planning.PlanningContext.
//
// Not part of the planner: it exists so the benchmark can report how many iterations per second
// plain C++ OMPL gets on the same problem as the Python bindings. It mirrors, step for step,
// the Python side's SE(2) space (bounds = workspace bounds), its state validity checker (C-space
// cube lookup with the exact polygon fallback, collision.py: state_free / exact_free /
// square_meets_polygon) and its motion validator (collision.py: motion_free). The planner makes
// its own default path-length objective, as on the Python side.
//
// Usage: ompl_bench DIR PLANNER SECONDS SEED [param=value ...]
//   DIR holds problem.txt, cube.bin and occupied.bin written by metareason_ros/offline/bench/native.py.
//   Prints one JSON object on stdout.
// Or:    ompl_bench DIR --check  < lines "x1 y1 yaw1 x2 y2 yaw2"
//   Prints "state_free(x2, y2, yaw2) motion_free(1 -> 2)" (0/1) per line, to test the checkers
//   against the Python kernels.
#include <ompl/base/MotionValidator.h>
#include <ompl/base/ProblemDefinition.h>
#include <ompl/base/SpaceInformation.h>
#include <ompl/base/spaces/SE2StateSpace.h>
#include <ompl/config.h>
#include <ompl/geometric/planners/prm/LazyPRMstar.h>
#include <ompl/geometric/planners/prm/PRMstar.h>
#include <ompl/geometric/planners/rrt/RRTstar.h>
#include <ompl/util/Console.h>
#include <ompl/util/RandomNumbers.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

namespace ob = ompl::base;
namespace og = ompl::geometric;

static const double EPS = 1e-7;  // as collision.py's kernels

struct CSpace
{
    int n_yaw = 0, h = 0, w = 0;
    std::vector<unsigned char> cube, occ;  // cube[(b * h + row) * w + col], occ[row * w + col]
    std::vector<double> fx, fy;            // footprint, metres
    double ox = 0, oy = 0, res = 1, inv_res = 1, margin = 0, radius = 0, step = 1;
    std::atomic<long> work{0};             // checked states, as PlanningContext.work

    // square_meets_polygon
    bool squareMeetsPolygon(double cx, double cy, double half, const double *pu, const double *pv,
                            int n) const
    {
        bool inside = false;
        const double hh = half + margin + EPS;
        for (int i = 0; i < n; ++i)
        {
            const int j = i + 1 < n ? i + 1 : 0;
            const double ax = pu[i], ay = pv[i], bx = pu[j], by = pv[j];
            if ((ay > cy) != (by > cy) && cx < ax + (cy - ay) * (bx - ax) / (by - ay))
                inside = !inside;
            if (std::min(ax, bx) <= cx + hh && std::max(ax, bx) >= cx - hh &&
                std::min(ay, by) <= cy + hh && std::max(ay, by) >= cy - hh)
            {
                const double nx = by - ay, ny = ax - bx;
                const double reach =
                    (half + EPS) * (std::abs(nx) + std::abs(ny)) + margin * std::sqrt(nx * nx + ny * ny);
                if (std::abs(nx * (cx - ax) + ny * (cy - ay)) <= reach + EPS)
                    return true;
            }
        }
        return inside;
    }

    // exact_free: the grown footprint against the occupancy grid; off the map is occupied.
    bool exactFree(double x, double y, double yaw) const
    {
        const int n = static_cast<int>(fx.size());
        double pu[64], pv[64];  // footprints are small; checked when loading
        const double c = std::cos(yaw), s = std::sin(yaw);
        double umin = INFINITY, umax = -INFINITY, vmin = INFINITY, vmax = -INFINITY;
        for (int i = 0; i < n; ++i)
        {
            pu[i] = (x + c * fx[i] - s * fy[i] - ox) * inv_res;
            pv[i] = (y + s * fx[i] + c * fy[i] - oy) * inv_res;
            umin = std::min(umin, pu[i]);
            umax = std::max(umax, pu[i]);
            vmin = std::min(vmin, pv[i]);
            vmax = std::max(vmax, pv[i]);
        }
        const int c0 = static_cast<int>(std::floor(umin - margin - EPS));
        const int c1 = static_cast<int>(std::floor(umax + margin + EPS));
        const int r0 = static_cast<int>(std::floor(vmin - margin - EPS));
        const int r1 = static_cast<int>(std::floor(vmax + margin + EPS));
        if (c0 < 0 || r0 < 0 || c1 >= w || r1 >= h)
            return false;
        for (int r = r0; r <= r1; ++r)
            for (int cc = c0; cc <= c1; ++cc)
                if (occ[r * w + cc] && squareMeetsPolygon(cc + 0.5, r + 0.5, 0.5, pu, pv, n))
                    return false;
        return true;
    }

    // state_free: one cube lookup; UNCERTAIN (1) falls back to the exact check.
    bool stateFree(double x, double y, double yaw) const
    {
        const double u = (x - ox) * inv_res, v = (y - oy) * inv_res;
        if (u < 0.0 || v < 0.0 || u >= w || v >= h)
            return false;
        int b = static_cast<int>(std::floor((yaw + M_PI) * (n_yaw / (2.0 * M_PI)))) % n_yaw;
        if (b < 0)
            b += n_yaw;
        const unsigned char k = cube[(static_cast<long>(b) * h + static_cast<int>(v)) * w + static_cast<int>(u)];
        if (k == 0)
            return true;
        if (k == 2)
            return false;
        return exactFree(x, y, yaw);
    }

    // motion_free: n sub-steps from the end state back towards (not including) the start.
    bool motionFree(double x1, double y1, double t1, double x2, double y2, double t2)
    {
        const double dx = x2 - x1, dy = y2 - y1;
        double dt = t2 - t1;
        if (dt > M_PI)
            dt -= 2.0 * M_PI;
        else if (dt < -M_PI)
            dt += 2.0 * M_PI;
        const int n = std::max(static_cast<int>(std::ceil((std::sqrt(dx * dx + dy * dy) + radius * std::abs(dt)) / step)), 1);
        for (int i = n; i > 0; --i)
        {
            const double f = static_cast<double>(i) / n;
            double t = t1 + f * dt;
            if (t >= M_PI)
                t -= 2.0 * M_PI;
            else if (t < -M_PI)
                t += 2.0 * M_PI;
            if (!stateFree(x1 + f * dx, y1 + f * dy, t))
            {
                work.fetch_add(n - i + 1, std::memory_order_relaxed);
                return false;
            }
        }
        work.fetch_add(n, std::memory_order_relaxed);
        return true;
    }
};

class CSpaceMotionValidator : public ob::MotionValidator
{
public:
    CSpaceMotionValidator(const ob::SpaceInformationPtr &si, CSpace &cs) : ob::MotionValidator(si), cs_(cs) {}

    bool checkMotion(const ob::State *s1, const ob::State *s2) const override
    {
        const auto *a = s1->as<ob::SE2StateSpace::StateType>();
        const auto *b = s2->as<ob::SE2StateSpace::StateType>();
        return cs_.motionFree(a->getX(), a->getY(), a->getYaw(), b->getX(), b->getY(), b->getYaw());
    }

    // As the Python validator: on failure, report the start as the last valid state.
    bool checkMotion(const ob::State *s1, const ob::State *s2, std::pair<ob::State *, double> &lastValid) const override
    {
        if (checkMotion(s1, s2))
            return true;
        lastValid.second = 0.0;
        if (lastValid.first != nullptr)
            si_->copyState(lastValid.first, s1);
        return false;
    }

private:
    CSpace &cs_;
};

template <typename T>
static void expect(std::istream &in, const char *label, T &value)
{
    std::string got;
    if (!(in >> got) || got != label || !(in >> value))
        throw std::runtime_error(std::string("problem.txt: expected ") + label);
}

static std::vector<unsigned char> readBytes(const std::string &path, size_t n)
{
    std::ifstream f(path, std::ios::binary);
    std::vector<unsigned char> out(n);
    if (!f.read(reinterpret_cast<char *>(out.data()), static_cast<std::streamsize>(n)))
        throw std::runtime_error("cannot read " + std::to_string(n) + " bytes from " + path);
    return out;
}

static std::string num(double v)
{
    if (!std::isfinite(v))
        return v > 0 ? "Infinity" : (v < 0 ? "-Infinity" : "NaN");
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.17g", v);
    return buf;
}

int main(int argc, char **argv)
try
{
    const bool check = argc == 3 && std::string(argv[2]) == "--check";
    if (argc < 5 && !check)
    {
        std::cerr << "usage: " << argv[0] << " DIR PLANNER SECONDS SEED [param=value ...]\n";
        return 2;
    }
    const std::string dir = argv[1], name = argv[2];
    const double seconds = check ? 0.0 : std::stod(argv[3]);
    const unsigned long seed = check ? 1 : std::stoul(argv[4]);
    ompl::msg::setLogLevel(ompl::msg::LOG_WARN);
    ompl::RNG::setSeed(static_cast<std::uint_fast32_t>(seed));  // before any RNG exists

    CSpace cs;
    double sx, sy, syaw, gx, gy, gyaw, tol, xmin, ymin, xmax, ymax;
    int n_fp;
    {
        std::ifstream in(dir + "/problem.txt");
        expect(in, "n_yaw", cs.n_yaw);
        expect(in, "height", cs.h);
        expect(in, "width", cs.w);
        expect(in, "origin_x", cs.ox);
        expect(in, "origin_y", cs.oy);
        expect(in, "resolution", cs.res);
        expect(in, "margin", cs.margin);
        expect(in, "radius", cs.radius);
        expect(in, "motion_step", cs.step);
        expect(in, "xmin", xmin);
        expect(in, "ymin", ymin);
        expect(in, "xmax", xmax);
        expect(in, "ymax", ymax);
        expect(in, "footprint", n_fp);
        if (n_fp < 3 || n_fp > 64)
            throw std::runtime_error("footprint must have 3..64 vertices");
        cs.fx.resize(n_fp);
        cs.fy.resize(n_fp);
        for (int i = 0; i < n_fp; ++i)
            if (!(in >> cs.fx[i] >> cs.fy[i]))
                throw std::runtime_error("problem.txt: bad footprint");
        expect(in, "start", sx);
        in >> sy >> syaw;
        expect(in, "goal", gx);
        in >> gy >> gyaw;
        expect(in, "goal_tolerance", tol);
        if (!in)
            throw std::runtime_error("problem.txt: truncated");
    }
    cs.inv_res = 1.0 / cs.res;
    cs.cube = readBytes(dir + "/cube.bin", static_cast<size_t>(cs.n_yaw) * cs.h * cs.w);
    cs.occ = readBytes(dir + "/occupied.bin", static_cast<size_t>(cs.h) * cs.w);
    if (check)
    {
        double a[6];
        while (std::cin >> a[0] >> a[1] >> a[2] >> a[3] >> a[4] >> a[5])
            std::cout << cs.stateFree(a[3], a[4], a[5]) << ' '
                      << cs.motionFree(a[0], a[1], a[2], a[3], a[4], a[5]) << '\n';
        return 0;
    }

    auto space = std::make_shared<ob::SE2StateSpace>();
    ob::RealVectorBounds bounds(2);
    bounds.setLow(0, xmin);
    bounds.setLow(1, ymin);
    bounds.setHigh(0, xmax);
    bounds.setHigh(1, ymax);
    space->setBounds(bounds);
    auto si = std::make_shared<ob::SpaceInformation>(space);
    CSpace *csp = &cs;
    si->setStateValidityChecker([csp](const ob::State *s) {
        csp->work.fetch_add(1, std::memory_order_relaxed);
        const auto *q = s->as<ob::SE2StateSpace::StateType>();
        return csp->stateFree(q->getX(), q->getY(), q->getYaw());
    });
    si->setMotionValidator(std::make_shared<CSpaceMotionValidator>(si, cs));
    si->setup();

    ob::ScopedState<ob::SE2StateSpace> start(space), goal(space);
    start->setXY(sx, sy);
    start->setYaw(syaw);
    goal->setXY(gx, gy);
    goal->setYaw(gyaw);
    auto pdef = std::make_shared<ob::ProblemDefinition>(si);
    pdef->setStartAndGoalStates(start, goal, tol);

    ob::PlannerPtr planner;
    if (name == "RRTstar")
        planner = std::make_shared<og::RRTstar>(si);
    else if (name == "PRMstar")
        planner = std::make_shared<og::PRMstar>(si);
    else if (name == "LazyPRMstar")
        planner = std::make_shared<og::LazyPRMstar>(si);
    else
        throw std::runtime_error("unknown planner " + name);
    for (int i = 5; i < argc; ++i)
    {
        const std::string kv = argv[i];
        const auto eq = kv.find('=');
        if (eq == std::string::npos || !planner->params().setParam(kv.substr(0, eq), kv.substr(eq + 1)))
            throw std::runtime_error("bad planner parameter " + kv);
    }
    planner->setProblemDefinition(pdef);
    planner->setup();
    cs.work = 0;

    const auto t0 = std::chrono::steady_clock::now();
    const ob::PlannerStatus status = planner->solve(ob::timedPlannerTerminationCondition(seconds));
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

    const auto &props = planner->getPlannerProgressProperties();
    const auto it = props.find("iterations INTEGER");
    const double iterations = it == props.end() ? NAN : std::stod(it->second());
    const bool exact = pdef->hasExactSolution();
    const double cost = exact ? pdef->getSolutionPath()->length() : INFINITY;

    std::cout << "{\"planner\": \"" << name << "\", \"seed\": " << seed << ", \"iterations\": " << num(iterations)
              << ", \"seconds\": " << num(elapsed) << ", \"exact_solution\": " << (exact ? "true" : "false")
              << ", \"status\": \"" << status.asString() << "\", \"final_cost\": " << num(cost)
              << ", \"work\": " << cs.work.load() << ", \"ompl_version\": \"" << OMPL_MAJOR_VERSION << "."
              << OMPL_MINOR_VERSION << "." << OMPL_PATCH_VERSION << "\"}" << std::endl;
    return 0;
}
catch (const std::exception &e)
{
    std::cerr << "ompl_bench: " << e.what() << "\n";
    return 1;
}
