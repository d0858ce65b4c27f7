#ifndef PANOLOC_TESTS_CLIENT_SVG_TEST_UTIL_H_
#define PANOLOC_TESTS_CLIENT_SVG_TEST_UTIL_H_

#include <string>
#include <vector>

#include "absl/strings/str_cat.h"

// Small checks on SVG text for the renderer's tests; no XML library.

namespace panoloc::client {

// Occurrences of `needle` in `text`.
inline int CountOf(const std::string& text, const std::string& needle) {
  int n = 0;
  for (size_t at = text.find(needle); at != std::string::npos; at = text.find(needle, at + 1)) {
    ++n;
  }
  return n;
}

// Empty when `xml` is one root element whose tags are balanced and properly nested, every tag
// has an even number of quotes and every '&' starts an entity; else what is wrong.
inline std::string XmlProblem(const std::string& xml) {
  std::vector<std::string> open;
  int roots = 0;
  size_t i = 0;
  while ((i = xml.find_first_of("<&", i)) != std::string::npos) {
    if (xml[i] == '&') {
      const size_t semi = xml.find(';', i);
      const std::string entity = xml.substr(i, semi == std::string::npos ? 0 : semi - i + 1);
      if (entity != "&amp;" && entity != "&lt;" && entity != "&gt;" && entity != "&quot;" &&
          entity != "&apos;") {
        return absl::StrCat("bare '&' at ", i);
      }
      ++i;
      continue;
    }
    if (xml.compare(i, 4, "<!--") == 0) {
      const size_t end = xml.find("-->", i);
      if (end == std::string::npos) return "unterminated comment";
      i = end + 3;
      continue;
    }
    if (xml.compare(i, 2, "<?") == 0) {
      const size_t end = xml.find("?>", i);
      if (end == std::string::npos) return "unterminated declaration";
      i = end + 2;
      continue;
    }
    const size_t end = xml.find('>', i);
    if (end == std::string::npos) return absl::StrCat("unterminated tag at ", i);
    const std::string tag = xml.substr(i + 1, end - i - 1);
    if (CountOf(tag, "\"") % 2 != 0) return "odd quotes in <" + tag + ">";
    if (tag.find('<') != std::string::npos) return "'<' inside <" + tag + ">";
    if (!tag.empty() && tag[0] == '/') {
      const std::string name = tag.substr(1);
      if (open.empty() || open.back() != name) {
        return absl::StrCat("</", name, "> closes <", open.empty() ? "" : open.back(), ">");
      }
      open.pop_back();
    } else if (tag.empty() || tag.back() != '/') {
      const std::string name = tag.substr(0, tag.find_first_of(" \t\n"));
      if (open.empty()) ++roots;
      open.push_back(name);
    } else if (open.empty()) {
      ++roots;
    }
    i = end + 1;
  }
  if (!open.empty()) return "<" + open.back() + "> is not closed";
  if (roots != 1) return absl::StrCat(roots, " root elements");
  return "";
}

// The value of attribute `attr` of the element with id="`id`"; empty when absent.
inline std::string AttributeOf(const std::string& svg, const std::string& id,
                               const std::string& attr) {
  const size_t at = svg.find(absl::StrCat("id=\"", id, "\""));
  if (at == std::string::npos) return "";
  const size_t start = svg.rfind('<', at);
  const size_t end = svg.find('>', at);
  const std::string tag = svg.substr(start, end - start);
  const std::string key = absl::StrCat(" ", attr, "=\"");
  const size_t k = tag.find(key);
  if (k == std::string::npos) return "";
  const size_t v = k + key.size();
  return tag.substr(v, tag.find('"', v) - v);
}

}  // namespace panoloc::client

#endif  // PANOLOC_TESTS_CLIENT_SVG_TEST_UTIL_H_
