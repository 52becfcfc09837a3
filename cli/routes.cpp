// fabmap make-routes: two simulated robots whose camera images are made from real
// photographs (cropped, rotated, warped, relit and noised differently on every visit), along
// routes that overlap, with exact ground truth: each place is one half of one photograph.
// fabmap route-report: scores the replies the robots got from the map server against that
// ground truth, and draws the routes with the loop closures (the paper's Fig. 3) and the
// best matched image pairs with their shared words (Figs. 6 and 7).

#include <fmt/format.h>
#include <fmt/os.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <set>
#include <sstream>

#include "commands.hpp"
#include "fabmap/image_folder.hpp"
#include "fabmap/model_io.hpp"
#include "statistics.hpp"

namespace fabmap::cli {

namespace {

namespace fs = std::filesystem;

constexpr int kViewWidth = 320, kViewHeight = 240;

struct WorldPlace {
  int photo;
  cv::Rect region;  // in the photo scaled to 640 px on its long side
  cv::Point2d position;
};

struct Step {
  std::string robot;
  std::uint64_t sequence;
  int place;
  cv::Point2d position;  // where the robot is drawn (offset from the place on revisits)
  std::string image;
};

// One camera view of `region`: a random crop of 80-92% of it, rotated by up to 4 degrees,
// perspective-warped by up to 3% per corner, relit and noised.
cv::Mat view(const cv::Mat& photo, cv::Rect region, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double s = 0.80 + 0.12 * u(rng);
  const double w = region.width * s, h = region.height * s;
  const double cx = region.x + region.width / 2.0 + (u(rng) - 0.5) * (region.width - w);
  const double cy = region.y + region.height / 2.0 + (u(rng) - 0.5) * (region.height - h);
  const double angle = (u(rng) - 0.5) * 8.0 * std::numbers::pi / 180.0;
  std::vector<cv::Point2f> source;
  for (auto [dx, dy] : {std::pair{-0.5, -0.5}, {0.5, -0.5}, {0.5, 0.5}, {-0.5, 0.5}}) {
    const double jx = dx * w + (u(rng) - 0.5) * 0.06 * w, jy = dy * h + (u(rng) - 0.5) * 0.06 * h;
    source.emplace_back(static_cast<float>(cx + jx * std::cos(angle) - jy * std::sin(angle)),
                        static_cast<float>(cy + jx * std::sin(angle) + jy * std::cos(angle)));
  }
  const std::vector<cv::Point2f> target = {{0, 0},
                                           {kViewWidth - 1.0f, 0},
                                           {kViewWidth - 1.0f, kViewHeight - 1.0f},
                                           {0, kViewHeight - 1.0f}};
  cv::Mat out;
  cv::warpPerspective(photo, out, cv::getPerspectiveTransform(source, target),
                      {kViewWidth, kViewHeight}, cv::INTER_LINEAR, cv::BORDER_REFLECT);
  const double contrast = 0.85 + 0.3 * u(rng), brightness = (u(rng) - 0.5) * 40.0;
  out.convertTo(out, -1, contrast, brightness);
  cv::Mat noise(out.size(), out.type());
  cv::randn(noise, cv::Scalar::all(0), cv::Scalar::all(1.5));
  cv::add(out, noise, out);
  return out;
}

void makeRoutes(const std::string& photosDir, const std::string& outDir, std::uint64_t seed) {
  const auto files = listImages(photosDir);
  std::vector<cv::Mat> photos;
  std::vector<WorldPlace> places;
  for (const auto& f : files) {
    cv::Mat img = cv::imread(f.string(), cv::IMREAD_COLOR);
    if (img.empty()) throw Error(fmt::format("cannot read photograph '{}'", f.string()));
    const double scale = 640.0 / std::max(img.cols, img.rows);
    cv::resize(img, img, {}, scale, scale, cv::INTER_AREA);
    const int p = static_cast<int>(photos.size());
    // Two places per photograph: its halves, which share no pixel.
    if (img.cols >= img.rows) {
      places.push_back({p, {0, 0, img.cols / 2, img.rows}, {}});
      places.push_back({p, {img.cols / 2, 0, img.cols - img.cols / 2, img.rows}, {}});
    } else {
      places.push_back({p, {0, 0, img.cols, img.rows / 2}, {}});
      places.push_back({p, {0, img.rows / 2, img.cols, img.rows - img.rows / 2}, {}});
    }
    photos.push_back(std::move(img));
  }
  const int n = static_cast<int>(places.size());
  if (n < 24)
    throw Error(fmt::format("{} places from '{}': need at least 12 photographs", n, photosDir));
  // Three quarters of the places on a loop (alpha's lap), the rest on a branch road that
  // only bravo takes.
  const int loop = n * 3 / 4, branch = n - loop;
  const double radius = 300.0;
  for (int k = 0; k < loop; ++k) {
    const double a = 2.0 * std::numbers::pi * k / loop;
    places[k].position = {400 + radius * std::cos(a), 400 + radius * std::sin(a)};
  }
  const cv::Point2d fork = places[loop - 1].position;
  for (int k = 0; k < branch; ++k)
    places[loop + k].position = fork + cv::Point2d((k + 1) * 20.0, -(k + 1) * 16.0);

  std::vector<Step> steps;
  auto walk = [&](const std::string& robot, const std::vector<std::pair<int, double>>& route) {
    std::uint64_t s = 0;
    for (auto [place, offset] : route) {
      const cv::Point2d c = places[place].position - cv::Point2d(400, 400);
      const double len = std::max(1.0, std::hypot(c.x, c.y));
      steps.push_back({robot, s, place,
                       place < loop ? places[place].position + c * (offset / len)
                                    : places[place].position + cv::Point2d(0, offset),
                       fmt::format("{}/{:04}.jpg", robot, s)});
      ++s;
    }
  };
  // alpha: one lap, then a quarter lap again (its own revisits). bravo: the second half of
  // alpha's lap (alpha's places), then the branch (new places).
  std::vector<std::pair<int, double>> alpha, bravo;
  for (int k = 0; k < loop; ++k) alpha.push_back({k, 0.0});
  for (int k = 0; k < loop / 4; ++k) alpha.push_back({k, -14.0});
  for (int k = loop / 2; k < loop; ++k) bravo.push_back({k, 14.0});
  for (int k = loop; k < n; ++k) bravo.push_back({k, 14.0});
  walk("alpha", alpha);
  walk("bravo", bravo);

  const fs::path out(outDir);
  fs::create_directories(out / "alpha");
  fs::create_directories(out / "bravo");
  fs::create_directories(out / "combined");
  std::mt19937_64 rng(seed);
  auto routes = fmt::output_file((out / "routes.csv").string());
  routes.print("robot,sequence,place,x,y,image\n");
  std::size_t index = 0;
  for (const Step& s : steps) {
    const cv::Mat img = view(photos[places[s.place].photo], places[s.place].region, rng);
    cv::imwrite((out / s.image).string(), img, {cv::IMWRITE_JPEG_QUALITY, 92});
    // The two routes one after the other, for `fabmap eval` (one sequence, one PR curve).
    const fs::path link = out / "combined" / fmt::format("{:04}.jpg", index++);
    fs::remove(link);
    fs::create_symlink(fs::path("..") / s.image, link);
    routes.print("{},{},{},{:.1f},{:.1f},{}\n", s.robot, s.sequence, s.place, s.position.x,
                 s.position.y, s.image);
  }
  auto gt = fmt::output_file((out / "combined-gt.csv").string());
  for (std::size_t i = 0; i < steps.size(); ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (steps[i].place == steps[j].place) gt.print("{},{}\n", i, j);
  auto pl = fmt::output_file((out / "places.csv").string());
  pl.print("place,photo,x,y\n");
  for (int k = 0; k < n; ++k)
    pl.print("{},{},{:.1f},{:.1f}\n", k, files[places[k].photo].filename().string(),
             places[k].position.x, places[k].position.y);
  spdlog::info("{} places from {} photographs; alpha {} images, bravo {} images -> '{}'", n,
               photos.size(), alpha.size(), bravo.size(), outDir);
}

// ---- route-report ----

struct Reply {
  std::uint64_t query;
  std::string status, decision, creator;
  std::uint32_t place = 0;
  double posterior = 0, roundTrip = 0, compute = 0;
  std::uint32_t placesBefore = 0;  // map places when the server took the request
};

std::vector<std::string> splitCsv(const std::string& line) {
  std::vector<std::string> out;
  std::string field;
  bool quoted = false;
  for (char c : line) {
    if (c == '"') {
      quoted = !quoted;
    } else if (c == ',' && !quoted) {
      out.push_back(field);
      field.clear();
    } else {
      field += c;
    }
  }
  out.push_back(field);
  return out;
}

std::vector<Reply> readReplies(const fs::path& file) {
  std::ifstream in(file);
  if (!in) throw Error(fmt::format("cannot read replies '{}'", file.string()));
  std::string line;
  std::getline(in, line);
  std::vector<Reply> out;
  while (std::getline(in, line)) {
    const auto f = splitCsv(line);
    if (f.size() < 15) throw Error(fmt::format("'{}': malformed line '{}'", file.string(), line));
    Reply r;
    r.query = std::stoull(f[0]);
    r.status = f[2];
    r.decision = f[3];
    r.place = static_cast<std::uint32_t>(std::stoul(f[4]));
    r.creator = f[5];
    r.posterior = f[7].empty() ? 0.0 : std::stod(f[7]);
    r.roundTrip = std::stod(f[10]);
    r.compute = std::stod(f[12]);
    r.placesBefore = static_cast<std::uint32_t>(std::stoul(f[13])) - (r.decision == "new-place");
    out.push_back(r);
  }
  return out;
}

// Draws `a` and `b` side by side with the keypoints whose word both images share, joined.
void drawSharedWords(const Vocabulary& vocabulary, const cv::Mat& a, const cv::Mat& b,
                     const std::string& title, const fs::path& png) {
  auto wordsOf = [&](const cv::Mat& img) {
    cv::Mat grey;
    cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
    // The words' features: the picture shows shared words.
    ImageFeatures f = extractFeatures(grey, vocabulary.features().wordsOnly());
    const double scale = static_cast<double>(img.cols) / std::max(1, f.size.width);
    for (auto& p : f.points) p *= static_cast<float>(scale);
    return std::pair{f.points, vocabulary.nearestWords(f.descriptors)};
  };
  const auto [pa, wa] = wordsOf(a);
  const auto [pb, wb] = wordsOf(b);
  std::map<WordId, std::size_t> firstInB;
  for (std::size_t i = 0; i < wb.size(); ++i) firstInB.emplace(wb[i], i);
  const int gap = 10, top = 40;
  cv::Mat canvas(std::max(a.rows, b.rows) + top, a.cols + gap + b.cols, CV_8UC3,
                 cv::Scalar::all(255));
  a.copyTo(canvas(cv::Rect(0, top, a.cols, a.rows)));
  b.copyTo(canvas(cv::Rect(a.cols + gap, top, b.cols, b.rows)));
  std::set<WordId> shared;
  std::size_t drawn = 0;
  for (std::size_t i = 0; i < wa.size(); ++i) {
    const auto it = firstInB.find(wa[i]);
    if (it == firstInB.end()) continue;
    shared.insert(wa[i]);
    if (drawn++ >= 80) continue;
    const cv::Scalar colour((wa[i] * 67) % 200 + 30, (wa[i] * 151) % 200 + 30,
                            (wa[i] * 29) % 200 + 30);
    const cv::Point2f p = pa[i] + cv::Point2f(0, top);
    const cv::Point2f q = pb[it->second] + cv::Point2f(static_cast<float>(a.cols + gap), top);
    cv::circle(canvas, p, 4, colour, 2, cv::LINE_AA);
    cv::circle(canvas, q, 4, colour, 2, cv::LINE_AA);
    cv::line(canvas, p, q, colour, 1, cv::LINE_AA);
  }
  cv::putText(canvas, fmt::format("{}: {} shared words", title, shared.size()), {8, 26},
              cv::FONT_HERSHEY_SIMPLEX, 0.42, cv::Scalar::all(0), 1, cv::LINE_AA);
  cv::imwrite(png.string(), canvas);
}

void routeReport(const std::string& routesDir, const std::vector<std::string>& replyFiles,
                 const std::string& modelFile, const std::string& outDir) {
  const fs::path dir(routesDir), out(outDir);
  fs::create_directories(out);
  std::map<std::pair<std::string, std::uint64_t>, Step> steps;
  {
    std::ifstream in(dir / "routes.csv");
    if (!in) throw Error(fmt::format("no routes.csv in '{}' (run fabmap make-routes)", routesDir));
    std::string line;
    std::getline(in, line);
    while (std::getline(in, line)) {
      const auto f = splitCsv(line);
      Step s{f[0], std::stoull(f[1]), std::stoi(f[2]), {std::stod(f[3]), std::stod(f[4])}, f[5]};
      steps[{s.robot, s.sequence}] = s;
    }
  }
  std::map<int, cv::Point2d> placePosition;
  for (const auto& [key, s] : steps)
    if (!placePosition.count(s.place) || s.position.y == 0)
      placePosition.emplace(s.place, s.position);
  // Replies: robot=file
  struct RobotReplies {
    std::string robot;
    std::vector<Reply> replies;
  };
  std::vector<RobotReplies> all;
  for (const auto& spec : replyFiles) {
    const auto eq = spec.find('=');
    if (eq == std::string::npos)
      throw Error(fmt::format("--replies '{}': expected ROBOT=FILE", spec));
    all.push_back({spec.substr(0, eq), readReplies(spec.substr(eq + 1))});
  }
  // Map place -> the step that made it (and so its true world place).
  std::map<std::uint32_t, Step> madeBy;
  for (const auto& rr : all)
    for (const auto& r : rr.replies)
      if (r.decision == "new-place") madeBy[r.place] = steps.at({rr.robot, r.query});

  fmt::print(
      "| robot | observations | new places | loop closures | correct | false | recall (of "
      "revisits) | median round trip ms | median update ms |\n");
  fmt::print("|---|---|---|---|---|---|---|---|---|\n");
  struct Closure {
    Step query, matched;
    double posterior;
    bool correct;
  };
  std::vector<Closure> closures;
  std::size_t totalCorrect = 0, totalFalse = 0, totalRevisits = 0;
  for (const auto& rr : all) {
    std::size_t loops = 0, correct = 0, revisits = 0, made = 0;
    std::vector<double> rtt, compute;
    for (const auto& r : rr.replies) {
      const Step& q = steps.at({rr.robot, r.query});
      rtt.push_back(r.roundTrip);
      compute.push_back(r.compute);
      // A revisit: a place of the map when the server took this request (ids below
      // placesBefore) shows the same world place.
      bool revisit = false;
      for (const auto& [id, step] : madeBy)
        if (id < r.placesBefore && step.place == q.place) revisit = true;
      revisits += revisit;
      if (r.decision == "new-place") ++made;
      if (r.decision != "loop-closure") continue;
      ++loops;
      const auto it = madeBy.find(r.place);
      const bool ok = it != madeBy.end() && it->second.place == q.place;
      correct += ok;
      if (it != madeBy.end()) closures.push_back({q, it->second, r.posterior, ok});
    }
    fmt::print("| {} | {} | {} | {} | {} | {} | {:.0f}% ({} of {}) | {:.2f} | {:.2f} |\n", rr.robot,
               rr.replies.size(), made, loops, correct, loops - correct,
               revisits ? 100.0 * correct / revisits : 0.0, correct, revisits, median(rtt),
               median(compute));
    totalCorrect += correct;
    totalFalse += loops - correct;
    totalRevisits += revisits;
  }
  fmt::print(
      "\nAll robots: {} correct loop closures, {} false: precision {:.1f}%, recall {:.1f}% "
      "of {} revisits\n",
      totalCorrect, totalFalse,
      totalCorrect + totalFalse ? 100.0 * totalCorrect / (totalCorrect + totalFalse) : 100.0,
      totalRevisits ? 100.0 * totalCorrect / totalRevisits : 0.0, totalRevisits);

  // Fig. 3: the routes, and a line from where each loop closure was detected to the place.
  cv::Mat map(800, 1000, CV_8UC3, cv::Scalar::all(255));
  const cv::Scalar alphaColour(200, 120, 30), bravoColour(30, 140, 230);
  for (const auto& rr : all) {
    const cv::Scalar colour = rr.robot == "alpha" ? alphaColour : bravoColour;
    cv::Point2d last;
    bool first = true;
    for (const auto& r : rr.replies) {
      const cv::Point2d p = steps.at({rr.robot, r.query}).position;
      if (!first && cv::norm(p - last) < 80) cv::line(map, last, p, colour, 2, cv::LINE_AA);
      cv::circle(map, p, 3, colour, cv::FILLED, cv::LINE_AA);
      last = p;
      first = false;
    }
  }
  for (const auto& c : closures) {
    const cv::Scalar colour = c.correct ? cv::Scalar(40, 170, 40) : cv::Scalar(30, 30, 220);
    cv::line(map, c.query.position, c.matched.position, colour, 2, cv::LINE_AA);
  }
  cv::putText(map, "routes: alpha (blue), bravo (orange); loop closures: green correct, red false",
              {20, 30}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar::all(0), 1, cv::LINE_AA);
  cv::putText(map,
              fmt::format("{} correct, {} false loop closures over {} revisits", totalCorrect,
                          totalFalse, totalRevisits),
              {20, 780}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar::all(0), 1, cv::LINE_AA);
  cv::imwrite((out / "routes.png").string(), map);

  // Figs. 6 and 7: the most confident loop closure of each robot, with the shared words.
  if (!modelFile.empty()) {
    const Model model = loadModel(modelFile);
    if (model.vocabulary) {
      for (const auto& rr : all) {
        const Closure* best = nullptr;
        for (const auto& c : closures)
          if (c.query.robot == rr.robot && c.correct && (!best || c.posterior > best->posterior))
            best = &c;
        if (!best) continue;
        drawSharedWords(*model.vocabulary, cv::imread((dir / best->query.image).string()),
                        cv::imread((dir / best->matched.image).string()),
                        fmt::format("{} matches {} (p = {:.3f})", best->query.image,
                                    best->matched.image, best->posterior),
                        out / fmt::format("matched-{}.png", rr.robot));
      }
    }
  }
  spdlog::info("figures written to '{}' (routes.png, matched-*.png)", outDir);
}

}  // namespace

void addRouteCommands(CLI::App& app) {
  auto photos = std::make_shared<std::string>(), out = std::make_shared<std::string>();
  auto seed = std::make_shared<std::uint64_t>(1);
  auto* m = app.add_subcommand(
      "make-routes", "two simulated robots' camera images from photographs, with ground truth");
  m->add_option("--photos", *photos, "folder of photographs (each gives two places)")->required();
  m->add_option("--out", *out, "folder to write alpha/, bravo/, combined/, routes.csv")->required();
  m->add_option("--seed", *seed, "seed of the views")->capture_default_str();
  m->callback([=] { makeRoutes(*photos, *out, *seed); });

  auto routes = std::make_shared<std::string>(), model = std::make_shared<std::string>(),
       report = std::make_shared<std::string>();
  auto replies = std::make_shared<std::vector<std::string>>();
  auto* r = app.add_subcommand("route-report",
                               "score the robots' replies against the routes; draw the figures");
  r->add_option("--routes", *routes, "folder written by make-routes")->required();
  r->add_option("--replies", *replies, "ROBOT=FILE written by fabmap stream --out")->required();
  r->add_option("--model", *model, "model (for the matched-words figures)");
  r->add_option("--out", *report, "folder for the figures")->required();
  r->callback([=] { routeReport(*routes, *replies, *model, *report); });
}

}  // namespace fabmap::cli
