#include "data/stats.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/fs.hpp"

namespace airtrack::data {
namespace {

std::string fmt_edge(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", v);
  return b;
}

std::string share(std::int64_t n, std::int64_t of) {
  char b[32];
  std::snprintf(b, sizeof b, "%5.1f %%", of > 0 ? 100.0 * double(n) / double(of) : 0.0);
  return b;
}

std::string row(const std::string& label, std::int64_t n, const std::string& extra = "") {
  char b[160];
  std::snprintf(b, sizeof b, "  %-28s %12lld  %s\n", label.c_str(), static_cast<long long>(n),
                extra.c_str());
  return b;
}

Json histogram_json(const Histogram& h) {
  Json bins = Json::array();
  for (std::size_t i = 0; i < h.counts.size(); ++i) {
    Json b;
    b["from"] = h.edges[i];
    b["to"] = i + 1 < h.edges.size() ? Json(h.edges[i + 1]) : Json(nullptr);
    b["count"] = h.counts[i];
    bins.push_back(b);
  }
  Json j;
  j["unit"] = h.unit;
  j["bins"] = bins;
  return j;
}

std::string histogram_text(const std::string& title, const Histogram& h) {
  std::string s = title + "\n";
  const std::int64_t top = std::max<std::int64_t>(
      1, h.counts.empty() ? 1 : *std::max_element(h.counts.begin(), h.counts.end()));
  for (std::size_t i = 0; i < h.counts.size(); ++i) {
    const std::string range =
        i + 1 < h.edges.size() ? "[" + fmt_edge(h.edges[i]) + ", " + fmt_edge(h.edges[i + 1]) + ")"
                               : ">= " + fmt_edge(h.edges[i]);
    char b[200];
    std::snprintf(b, sizeof b, "  %-16s %12lld  %s  %s\n", range.c_str(),
                  static_cast<long long>(h.counts[i]), share(h.counts[i], h.total()).c_str(),
                  std::string(std::size_t(40 * h.counts[i] / top), '#').c_str());
    s += b;
  }
  return s;
}

cv::Scalar class_colour(ObjectClass c) {
  switch (c) {
    case ObjectClass::kAirplane:
      return {0, 0, 255};
    case ObjectClass::kHelicopter:
      return {0, 160, 255};
    case ObjectClass::kBird:
      return {0, 220, 0};
    case ObjectClass::kDrone:
      return {255, 0, 255};
    case ObjectClass::kFlock:
      return {255, 200, 0};
    default:
      return {255, 255, 0};
  }
}

void text(cv::Mat& img, const std::string& s, cv::Point at, double scale = 0.45,
          cv::Scalar colour = {255, 255, 255}) {
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv::LINE_AA);
}

std::string object_label(const Object& o) {
  if (!o.has_range()) return o.id + ", no range";
  char b[32];
  std::snprintf(b, sizeof b, ", %.0f m", double(o.range_m));
  return o.id + b;
}

// A `side` x `side` crop centred on the box (zero outside the image).
cv::Mat crop_around(const cv::Mat& img, const Box& box, int side, cv::Rect& where) {
  where = cv::Rect(int(std::lround(box.cx() - side / 2.0)), int(std::lround(box.cy() - side / 2.0)),
                   side, side);
  cv::Mat out(side, side, img.type(), cv::Scalar::all(0));
  const cv::Rect inside = where & cv::Rect(0, 0, img.cols, img.rows);
  if (inside.area() > 0) img(inside).copyTo(out(inside - where.tl()));
  return out;
}

struct Pick {
  int flight, frame;
};

// Up to `n` frames spread evenly over the dataset, frames with objects first.
std::vector<Pick> pick_frames(const Dataset& d, int n) {
  std::vector<Pick> with, without;
  for (int f = 0; f < int(d.flights.size()); ++f)
    for (int i = 0; i < int(d.flights[f].frames.size()); ++i)
      (d.flights[f].frames[i].objects.empty() ? without : with).push_back({f, i});
  std::vector<Pick> out;
  auto take = [&](const std::vector<Pick>& from, int k) {
    for (int j = 0; j < k; ++j)
      out.push_back(from[std::size_t((j + 0.5) * double(from.size()) / k)]);
  };
  const int a = std::min<int>(n, int(with.size()));
  take(with, a);
  take(without, std::min<int>(n - a, int(without.size())));
  std::sort(out.begin(), out.end(), [](const Pick& x, const Pick& y) {
    return x.flight != y.flight ? x.flight < y.flight : x.frame < y.frame;
  });
  return out;
}

}  // namespace

Histogram::Histogram(std::string u, std::vector<double> e)
    : unit(std::move(u)), edges(std::move(e)), counts(edges.size(), 0) {}

void Histogram::add(double v) {
  if (edges.empty() || std::isnan(v)) return;
  // upper_bound: the first edge above v; v's bin is the one before it.
  const auto it = std::upper_bound(edges.begin(), edges.end(), v);
  const std::size_t i = it == edges.begin() ? 0 : std::size_t(it - edges.begin()) - 1;
  ++counts[i];
}

std::int64_t Histogram::total() const {
  std::int64_t t = 0;
  for (auto c : counts) t += c;
  return t;
}

DatasetStats compute_stats(const Dataset& dataset) {
  DatasetStats s;
  s.range_m = Histogram("m", {0, 250, 500, 750, 1000, 1500, 2000, 3000, 5000});
  s.box_area_px = Histogram("px^2", {0, 4, 16, 64, 256, 1024, 4096, 16384});
  s.flights = std::int64_t(dataset.flights.size());
  for (const Flight& f : dataset.flights) {
    s.frames += std::int64_t(f.frames.size());
    for (const Frame& fr : f.frames) {
      if (fr.objects.empty()) ++s.frames_without_objects;
      for (const Object& o : fr.objects) {
        ++s.objects;
        ++s.objects_by_class[std::size_t(o.cls)];
        if (o.has_range()) {
          ++s.objects_with_range;
          s.range_m.add(o.range_m);
        }
        s.box_area_px.add(o.box.area());
        switch (o.horizon) {
          case Horizon::kAbove:
            ++s.above_horizon;
            break;
          case Horizon::kBelow:
            ++s.below_horizon;
            break;
          case Horizon::kUnclear:
            ++s.unclear_horizon;
            break;
        }
      }
    }
  }
  return s;
}

Json stats_to_json(const DatasetStats& s) {
  Json j;
  j["flights"] = s.flights;
  j["frames"] = s.frames;
  j["frames_without_objects"] = s.frames_without_objects;
  j["objects"] = s.objects;
  Json by_class = Json::object();
  for (int c = 0; c < kNumObjectClasses; ++c)
    by_class[class_name(ObjectClass(c))] = s.objects_by_class[std::size_t(c)];
  j["objects_by_class"] = by_class;
  j["objects_with_range"] = s.objects_with_range;
  j["above_horizon"] = s.above_horizon;
  j["below_horizon"] = s.below_horizon;
  j["unclear_horizon"] = s.unclear_horizon;
  j["range_histogram"] = histogram_json(s.range_m);
  j["box_area_histogram"] = histogram_json(s.box_area_px);
  return j;
}

std::string format_stats(const DatasetStats& s) {
  std::string t;
  t += row("flights", s.flights);
  t += row("frames", s.frames);
  t += row("frames without objects", s.frames_without_objects,
           share(s.frames_without_objects, s.frames));
  t += row("objects", s.objects);
  for (int c = 0; c < kNumObjectClasses; ++c) {
    const std::int64_t n = s.objects_by_class[std::size_t(c)];
    if (n > 0 || c != int(ObjectClass::kOther))
      t += row(std::string("  ") + class_name(ObjectClass(c)), n, share(n, s.objects));
  }
  t += row("objects with range", s.objects_with_range, share(s.objects_with_range, s.objects));
  t += row("above horizon", s.above_horizon, share(s.above_horizon, s.objects));
  t += row("below horizon", s.below_horizon, share(s.below_horizon, s.objects));
  t += row("unclear horizon", s.unclear_horizon, share(s.unclear_horizon, s.objects));
  t += "\n" + histogram_text("range (m), objects with a range:", s.range_m);
  t += "\n" + histogram_text("box area (px^2), all objects:", s.box_area_px);
  return t;
}

cv::Mat render_preview(const Dataset& dataset, ImageLoader& loader, const PreviewParams& p) {
  if (p.frames < 1 || p.thumb_width < 16 || p.crop < 4 || p.zoom < 1 || p.max_objects < 0)
    config_error(
        "preview: frames >= 1, thumb_width >= 16, crop >= 4, zoom >= 1 and "
        "max_objects >= 0 expected");
  const std::vector<Pick> picks = pick_frames(dataset, p.frames);
  if (picks.empty()) input_error("preview: the dataset has no frames");

  const int tile = p.crop * p.zoom, pad = 8, header = 22, label_h = 20;
  struct Row {
    cv::Mat thumb;
    std::vector<cv::Mat> tiles;
    std::string title;
  };
  std::vector<Row> rows;
  int thumb_h_max = 0;
  for (const Pick& pick : picks) {
    const Flight& flight = dataset.flights[std::size_t(pick.flight)];
    const Frame& frame = flight.frames[std::size_t(pick.frame)];
    cv::Mat img = loader.load(flight, frame);
    const bool missing = img.empty();
    if (missing) img = cv::Mat(flight.height, flight.width, CV_8UC1, cv::Scalar(64));
    Row r;
    const double scale = double(p.thumb_width) / img.cols;
    cv::Mat small;
    cv::resize(img, small, cv::Size(p.thumb_width, std::max(1, int(img.rows * scale))), 0, 0,
               cv::INTER_AREA);
    cv::cvtColor(small, r.thumb, cv::COLOR_GRAY2BGR);
    for (const Object& o : frame.objects) {
      // At least 10 px on the thumbnail: a 4 px aircraft is under a pixel after downscaling.
      const double w = std::max(10.0, o.box.w * scale), h = std::max(10.0, o.box.h * scale);
      const cv::Point tl(int(o.box.cx() * scale - w / 2), int(o.box.cy() * scale - h / 2));
      cv::rectangle(r.thumb, cv::Rect(tl, cv::Size(int(w), int(h))), class_colour(o.cls), 1);
    }
    if (missing) text(r.thumb, "image missing", {10, r.thumb.rows / 2}, 0.8, {0, 0, 255});
    char title[160];
    std::snprintf(title, sizeof title, "%s  frame %d  %zu object%s", flight.id.c_str(), frame.index,
                  frame.objects.size(), frame.objects.size() == 1 ? "" : "s");
    r.title = title;
    if (int(frame.objects.size()) > p.max_objects)
      r.title +=
          " (" + std::to_string(frame.objects.size() - std::size_t(p.max_objects)) + " not shown)";
    for (std::size_t k = 0; k < frame.objects.size() && int(k) < p.max_objects; ++k) {
      const Object& o = frame.objects[k];
      // Large objects get a larger crop, scaled to the same tile.
      const int side = std::max(p.crop, int(std::ceil(std::max(o.box.w, o.box.h))) + 8);
      cv::Rect where;
      const cv::Mat c = crop_around(img, o.box, side, where);
      cv::Mat zoomed, t(tile + label_h, tile, CV_8UC3, cv::Scalar::all(0));
      cv::resize(c, zoomed, cv::Size(tile, tile), 0, 0, cv::INTER_NEAREST);
      cv::cvtColor(zoomed, t(cv::Rect(0, 0, tile, tile)), cv::COLOR_GRAY2BGR);
      const double z = double(tile) / side;
      // One tile pixel outside the box, so the outline never covers the object's own pixels.
      const cv::Rect box(int(std::floor((o.box.x - where.x) * z)) - 1,
                         int(std::floor((o.box.y - where.y) * z)) - 1,
                         std::max(1, int(std::ceil(o.box.w * z))) + 2,
                         std::max(1, int(std::ceil(o.box.h * z))) + 2);
      cv::rectangle(t, box, class_colour(o.cls), 1);
      text(t, object_label(o), {3, tile + 15}, 0.42);
      r.tiles.push_back(t);
    }
    thumb_h_max = std::max(thumb_h_max, r.thumb.rows);
    rows.push_back(std::move(r));
  }

  const int row_h = header + std::max(thumb_h_max, tile + label_h) + pad;
  const int width = pad + p.thumb_width + p.max_objects * (pad + tile) + pad;
  cv::Mat sheet(int(rows.size()) * row_h + pad, std::max(width, p.thumb_width + 2 * pad), CV_8UC3,
                cv::Scalar(32, 32, 32));
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const int y = pad + int(i) * row_h;
    text(sheet, rows[i].title, {pad, y + 15});
    rows[i].thumb.copyTo(sheet(cv::Rect(pad, y + header, rows[i].thumb.cols, rows[i].thumb.rows)));
    for (std::size_t k = 0; k < rows[i].tiles.size(); ++k) {
      const cv::Mat& t = rows[i].tiles[k];
      t.copyTo(sheet(
          cv::Rect(pad + p.thumb_width + pad + int(k) * (tile + pad), y + header, t.cols, t.rows)));
    }
  }
  return sheet;
}

void write_preview(const std::filesystem::path& png, const Dataset& dataset, ImageLoader& loader,
                   const PreviewParams& params) {
  const cv::Mat sheet = render_preview(dataset, loader, params);
  std::vector<uchar> bytes;
  if (!cv::imencode(".png", sheet, bytes)) runtime_error(png.string() + ": PNG encoding failed");
  write_file_atomic(png,
                    std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

}  // namespace airtrack::data
