/PROG  DPC_PATH
/ATTR
OWNER		= MNEDITOR;
COMMENT		= "dpc path, modal DPM";
PROG_SIZE	= 0;
CREATE		= DATE 24-01-01  TIME 00:00:00;
MODIFIED	= DATE 24-01-01  TIME 00:00:00;
FILE_NAME	= ;
VERSION		= 0;
LINE_COUNT	= 42;
MEMORY_SIZE	= 0;
PROTECT		= READ_WRITE;
TCD:  STACK_SIZE	= 0,
      TASK_PRIORITY	= 50,
      TIME_SLICE	= 0,
      BUSY_LAMP_OFF	= 0,
      ABORT_REQUEST	= 0,
      PAUSE_REQUEST	= 0;
DEFAULT_GROUP	= 1,*,*,*,*;
CONTROL_CODE	= 00000000 00000000;
/MN
   1:  !UNTESTED ON A CONTROLLER ;
   2:  !path mode: modal DPM (schedule 2) ;
   3:  !along L / C statements of the ;
   4:  !path buffer PR[101..] written by ;
   5:  !DPCSRV; R[101..] motion per point ;
   6:  !(1 L, 2 C via, 3 C end) ;
   7:  !R[81] points, R[82] mm/sec, ;
   8:  !R[83] dwell sec ;
   9:  R[85:DPC path i]=100 ;
  10:  R[88:DPC path end]=0 ;
  11:  Track DPM[2] ;
  12:  R[87:DPC path state]=1 ;
  13:  !the dwell: the first correction ;
  14:  WAIT R[83:DPC dwell s] ;
  15:  LBL[1] ;
  16:  R[85:DPC path i]=R[85:DPC path i]+1 ;
  17:  IF R[85:DPC path i]>100+R[81:DPC points],JMP LBL[9] ;
  18:  R[86:DPC path j]=R[85:DPC path i]+1 ;
  19:  IF R[R[85:DPC path i]]=2,JMP LBL[2] ;
  20:  !the last statement stops FINE ;
  21:  IF R[85:DPC path i]=100+R[81:DPC points],JMP LBL[3] ;
  22:  L PR[R[85:DPC path i]] R[82:DPC speed]mm/sec CNT100    ;
  23:  JMP LBL[1] ;
  24:  LBL[3] ;
  25:  L PR[R[85:DPC path i]] R[82:DPC speed]mm/sec FINE    ;
  26:  JMP LBL[1] ;
  27:  LBL[2] ;
  28:  IF R[86:DPC path j]=100+R[81:DPC points],JMP LBL[4] ;
  29:  C PR[R[85:DPC path i]]
    :  PR[R[86:DPC path j]] R[82:DPC speed]mm/sec CNT100    ;
  30:  R[85:DPC path i]=R[86:DPC path j] ;
  31:  JMP LBL[1] ;
  32:  LBL[4] ;
  33:  C PR[R[85:DPC path i]]
    :  PR[R[86:DPC path j]] R[82:DPC speed]mm/sec FINE    ;
  34:  R[85:DPC path i]=R[86:DPC path j] ;
  35:  JMP LBL[1] ;
  36:  LBL[9] ;
  37:  !at the end, in the schedule, ;
  38:  !until PATH_END (R[88]) ;
  39:  R[87:DPC path state]=2 ;
  40:  WAIT R[88:DPC path end]=1    ;
  41:  Track End ;
  42:  R[87:DPC path state]=0 ;
/POS
/END
