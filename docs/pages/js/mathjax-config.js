// MathJax 3 configuration for pymdownx.arithmatex (generic mode): it wraps inline
// mathematics in \( \) and display mathematics in \[ \] inside span/div.arithmatex.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"]],
    displayMath: [["\\[", "\\]"]],
    processEscapes: true,
    processEnvironments: true
  },
  options: {
    ignoreHtmlClass: ".*|",
    processHtmlClass: "arithmatex"
  },
  loader: { load: [] }
};
