// The one shape of a page's parts (the run page's charts, validation, episodes and viewer; the
// compare page's curves, results and paired comparison): a function draws the panel into the
// element it is given and returns this, with whatever else the page may tell it.

export interface Panel {
  /** Stop its requests, timers and charts: the page is going away. */
  destroy(): void;
}
